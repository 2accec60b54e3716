"""The network's forward as a TorchScript trace: the same operations, without Python between them.

A trace records the operations of one call. Sizes the forward takes from tensor shapes stay
symbolic in it, so ``ConditionalNet.forward`` takes every size from a shape (never ``len``) and
branches only on its spec; a trace made on one input then runs inputs of any number of plans,
vehicles and targets. ``TracedForward`` traces a network once, on a made-up scene, and checks the
trace against the network on another scene of other sizes before it is used (it raises if they
differ). The parameters stay the network's own tensors (the trace is not frozen), so changing the
network's weights in place changes the trace's.

``min_mode_prob`` (``ConditionalNet.forward``'s) is a constant of a trace: one trace per value, each
built and checked on its first call (the planner uses one value, evaluation 0). The kept (row, mode)
pairs are selected inside the trace (``nonzero`` and indexing by its result stay dynamic), so their
number may differ from call to call.

The trace runs the same operations as the network, so its outputs are the network's bit for bit
(the check allows 1e-5); it saves the Python between them (``experiments/bench_predictor.py
--compile trace``; figures and the torch.compile comparison in the README).
"""

from __future__ import annotations

import warnings

import torch
from torch import nn

from citsim.models.batch import FUTURE_TIMES, ModelInput
from citsim.models.network import ConditionalNet

OUTPUTS = ("mean", "sigma", "rho", "mode_logp", "lat_logp", "lon_logp")
TOLERANCE = dict(rtol=1e-5, atol=1e-5)


class _OnFields(nn.Module):
    """The network on ``ModelInput``'s fields, returning ``OUTPUTS`` as a tuple (what a trace takes)."""

    def __init__(self, net: ConditionalNet, min_mode_prob: float):
        super().__init__()
        self.net = net
        self.min_mode_prob = min_mode_prob

    def forward(self, history, velocity, agent_mask, target_scene, target_agent, plans):
        out = self.net(ModelInput(history, velocity, agent_mask, target_scene, target_agent, plans), self.min_mode_prob)
        return tuple(out[name] for name in OUTPUTS)


def _fields(inp: ModelInput) -> tuple[torch.Tensor, ...]:
    return inp.history, inp.velocity, inp.agent_mask, inp.target_scene, inp.target_agent, inp.plans


def example_input(plans: int, agents: int, seed: int) -> ModelInput:
    """A made-up scene: ``agents`` slots (0 = the ego) on three lanes within +-40 m at 20-30 m/s, every
    third other slot not tracked now, the tracked others the targets, and ``plans`` straight ego plans."""
    gen = torch.Generator().manual_seed(seed)
    lane = torch.randint(-1, 2, (agents,), generator=gen)
    now = torch.stack([torch.rand(agents, generator=gen) * 80 - 40, lane * 4.0], 1)
    now[0] = 0.0
    velocity = torch.stack([20 + 10 * torch.rand(agents, generator=gen), torch.zeros(agents)], 1)
    back = torch.arange(-15, 1, dtype=torch.float32)[:, None] * 0.2  # 16 history frames, 0.2 s apart
    history = now[:, None] + velocity[:, None] * back
    tracked = torch.arange(agents) % 3 != 2
    targets = torch.nonzero(tracked & (torch.arange(agents) > 0))[:, 0]
    times = torch.as_tensor(FUTURE_TIMES, dtype=torch.float32)
    speeds = velocity[0, 0] + torch.linspace(-3, 3, plans)
    plan_xy = torch.stack([speeds[:, None] * times, torch.linspace(-4, 4, plans)[:, None] * times / times[-1]], 2)
    return ModelInput(history[None], velocity[None], tracked[None], torch.zeros_like(targets), targets, plan_xy[None])


def trace(net: ConditionalNet, min_mode_prob: float = 0.0) -> torch.jit.ScriptModule:
    """``net``'s forward with ``min_mode_prob`` traced, checked against the network on a scene of other sizes."""
    module = _OnFields(net.eval(), min_mode_prob)
    example, check = example_input(plans=9, agents=21, seed=0), example_input(plans=4, agents=8, seed=1)
    with torch.no_grad(), warnings.catch_warnings():
        # the tracer warns where Python values become constants (spec branches, the constant frame
        # times) and that torch.jit.trace is deprecated (torch is pinned; the check below guards it)
        warnings.simplefilter("ignore", torch.jit.TracerWarning)
        warnings.filterwarnings("ignore", message=r"`torch\.jit\.trace", category=DeprecationWarning)
        traced = torch.jit.trace(module, _fields(example), check_trace=False)
        for name, got, want in zip(OUTPUTS, traced(*_fields(check)), module(*_fields(check))):
            try:
                torch.testing.assert_close(got, want, **TOLERANCE)
            except AssertionError as error:
                raise RuntimeError(f"the traced {name} differs from the network's on 4 plans x 8 slots "
                                   f"(min_mode_prob {min_mode_prob}): {error}") from None
    return traced


class TracedForward:
    """``net(inp, min_mode_prob)`` as a trace: the same outputs (to 1e-5, checked when each value's trace is
    built: 0 at construction, any other on its first call), less time per call."""

    def __init__(self, net: ConditionalNet):
        self.net = net
        self._traces = {0.0: trace(net)}

    def __call__(self, inp: ModelInput, min_mode_prob: float = 0.0) -> dict[str, torch.Tensor]:
        if min_mode_prob not in self._traces:
            self._traces[min_mode_prob] = trace(self.net, min_mode_prob)
        return dict(zip(OUTPUTS, self._traces[min_mode_prob](*_fields(inp))))

"""The Intention Fusion Decoder's heads: maneuver probabilities and per-mode Gaussian trajectories.

Lateral (keep, left, right) and longitudinal (normal, brake) softmax heads
give the mode probabilities p(lat) * p(lon) (mode m = lat * 2 + lon). For
each of the 6 modes the intention vector plus the maneuver's one-hot codes
is the constant input of an LSTM (128 units) whose outputs are per-frame
displacements (metres) and the Gaussian spread of every frame. The mean is
the current position plus the cumulative sum of the displacements; each
displacement is the network's output added to the current-velocity step (a
constant-velocity prior, so that an untrained residual already extrapolates
the track). sigma = MIN_SIGMA + growth * t + exp(.) at horizon t (``growth``
0 by default; the shipped models use 0.05 m/s, so no model claims to know a
position 2 s ahead to 5 cm: without it, long training drove some lateral
sigmas to the floor and a few lane changes cost NLL ~1000 each), and
rho = RHO_MAX * tanh(.).

Speed: the LSTM's input is the same at every step, so its input gates are
computed once per target (plus one vector per maneuver code), and each LSTM
step emits ``frames_per_step`` frames (default 5: one step per second,
5 Hz outputs; 1 = one step per frame as in CS-LSTM/PiP). With 9 plans x 20
targets x 6 modes = 1080 sequences, 25 steps of a 128-unit LSTM alone cost
about 90 ms on this CPU, 5 steps fit the planner's budget. The gates are
reordered (i, f, o, g) and laid out gate-major for the steps, so that every
gate is one contiguous block, and the cell gate's weights are doubled for the
steps, so that one sigmoid call covers all four gates: tanh(x) = 2 sigmoid(2 x)
- 1 (the cell's tanh too; torch's tanh took 3x a sigmoid's time on this CPU).
With ``modes_apart`` (the conditional models, whose K x T rows are many) the
modes run one after another, each a sixth of the rows, so that a step's gates
stay in the cache (5-10 % less time for the LSTM than all rows at once); a
marginal model's T rows run at once (six times the operations cost more there).

With ``min_mode_prob`` > 0 only the (row, mode) pairs whose probability reaches it (and every row's most
probable mode) run the LSTM, gathered into one batch that runs in ``PAIR_PARTS`` parts (each at most 2 B rows;
the highway scene's 9 x 20 rows keep 947 pairs, which in one part ran 9 % slower than in six, in three 1-2 %
faster; the synthetic scene's 319 ran 2-4 % faster in three parts than in six: a step's fixed costs); a left-out mode
gets log-probability -inf and its row's most probable mode's mean, sigma and rho, and the kept modes'
log-probabilities are renormalised (``citsim.predictors.base``). The kept pairs' outputs are the full decoder's (to float rounding: the batch
differs). 0 (the default, and training's) runs every mode as before.
"""

from __future__ import annotations

import torch
from torch import nn
from torch.nn import functional as F

from citsim.predictors.base import MIN_SIGMA, NUM_MODES
from envs.dataset import LATERAL_MANEUVERS, LONGITUDINAL_MANEUVERS
from envs.scene import FRAME_DT, FUTURE_FRAMES

PAIR_PARTS = 3  # the kept (row, mode) pairs run the LSTM in this many parts (module docstring)
RHO_MAX = 0.99  # keeps 1 - rho^2 away from zero
N_LAT, N_LON = len(LATERAL_MANEUVERS), len(LONGITUDINAL_MANEUVERS)
GAUSS_PARAMS = 5  # dx, dy, log sigma x, log sigma y, atanh-ish rho


def mode_codes() -> torch.Tensor:
    """(6, 5) one-hot lateral code followed by one-hot longitudinal code, mode m = lat * 2 + lon."""
    m = torch.arange(NUM_MODES)
    return torch.cat([nn.functional.one_hot(m // N_LON, N_LAT), nn.functional.one_hot(m % N_LON, N_LON)], 1).float()


class ManeuverDecoder(nn.Module):
    def __init__(self, in_dim: int, hidden: int = 128, frames_per_step: int = 5, sigma_floor_growth: float = 0.0,
                 modes_apart: bool = False):
        super().__init__()
        self.modes_apart = modes_apart
        if FUTURE_FRAMES % frames_per_step:
            raise ValueError(f"frames_per_step {frames_per_step} does not divide {FUTURE_FRAMES} frames")
        self.hidden = hidden
        self.steps = FUTURE_FRAMES // frames_per_step
        self.lateral = nn.Linear(in_dim, N_LAT)
        self.longitudinal = nn.Linear(in_dim, N_LON)
        self.gates_in = nn.Linear(in_dim, 4 * hidden)
        self.gates_code = nn.Linear(N_LAT + N_LON, 4 * hidden, bias=False)
        self.gates_hidden = nn.Parameter(torch.empty(hidden, 4 * hidden).uniform_(-hidden ** -0.5, hidden ** -0.5))
        self.out = nn.Linear(hidden, frames_per_step * GAUSS_PARAMS)
        self.register_buffer("codes", mode_codes(), persistent=False)
        times = torch.arange(1, FUTURE_FRAMES + 1, dtype=torch.float32) * FRAME_DT
        self.register_buffer("step_order", torch.tensor([0, 1, 3, 2]), persistent=False)
        self.register_buffer("step_scale", torch.tensor([1.0, 1.0, 1.0, 2.0])[:, None, None], persistent=False)
        self.register_buffer("sigma_floor", (MIN_SIGMA + sigma_floor_growth * times)[:, None], persistent=False)

    def _run_lstm(self, gates_in: torch.Tensor, w_hidden: torch.Tensor) -> torch.Tensor:
        """(4, B, H) constant input gates and (4, H, H) hidden weights, gates i, f, o, 2 g (the cell gate doubled,
        ``step_scale``) -> the output layer on the states (steps, B, frames_per_step * 5).

        Gate-major, so that every gate is one contiguous block: elementwise kernels on the column slices of a
        (B, 4H) matrix ran 3x slower here. (Writing into preallocated buffers in place saved another 6 % of
        the loop, but autograd cannot train through that.)
        """
        h = cell = None  # cell: twice the LSTM's cell state c, so that tanh(c) = 2 sigmoid(cell) - 1
        states = []
        for _ in range(self.steps):
            gates = gates_in if h is None else torch.baddbmm(gates_in, h.expand(4, -1, -1), w_hidden)  # h_0 = 0
            act = torch.sigmoid(gates)
            added = torch.addcmul(act[0] * -2, act[0], act[3], value=4)  # 2 i tanh(g) = 2 i (2 sigmoid(2 g) - 1)
            cell = added if cell is None else torch.addcmul(added, act[1], cell)
            h = act[2] * (torch.sigmoid(cell) * 2 - 1)
            states.append(h)
        return self.out(torch.stack(states))

    def _gaussian(self, o: torch.Tensor, position: torch.Tensor, velocity: torch.Tensor) -> torch.Tensor:
        """LSTM outputs (steps, R, frames_per_step * 5) and each row's position, velocity (R, 2) ->
        (5, R, 25): mean x, y, sigma x, y, rho per frame."""
        o = o.view(self.steps, o.shape[1], -1, GAUSS_PARAMS).permute(3, 1, 0, 2).reshape(GAUSS_PARAMS, -1,
                                                                                        FUTURE_FRAMES)
        mean = position.T[:, :, None] + torch.cumsum(o[:2] + (velocity * FRAME_DT).T[:, :, None], dim=2)
        return torch.cat([mean, self.sigma_floor[:, 0] + torch.exp(o[2:4]), RHO_MAX * torch.tanh(o[4:])])

    def forward(self, z: torch.Tensor, position: torch.Tensor, velocity: torch.Tensor,
                min_mode_prob: float = 0.0) -> dict[str, torch.Tensor]:
        """z (B, in_dim); position, velocity (B, 2) now -> mean (B, 6, 25, 2), sigma, rho, mode_logp (B, 6);
        modes less probable than ``min_mode_prob`` left out (module docstring)."""
        b = z.shape[0]
        lat = torch.log_softmax(self.lateral(z), -1)
        lon = torch.log_softmax(self.longitudinal(z), -1)
        mode_logp = (lat[:, :, None] + lon[:, None, :]).reshape(b, NUM_MODES)

        def gate_major(x: torch.Tensor) -> torch.Tensor:  # (N, 4H) stored i, f, g, o -> (4, N, H) i, f, o, 2 g
            return x.view(x.shape[0], 4, -1).transpose(0, 1)[self.step_order] * self.step_scale

        w_hidden = gate_major(self.gates_hidden)  # (4, H, H)
        if min_mode_prob > 0:
            best = mode_logp.argmax(1)
            kept = (mode_logp.exp() >= min_mode_prob) | F.one_hot(best, NUM_MODES).bool()  # (B, 6)
            row, mode = torch.nonzero(kept, as_tuple=True)  # the kept pairs, row-major

            def step_rows(w: torch.Tensor) -> torch.Tensor:  # (4H, ...) stored i, f, g, o -> rows i, f, o, 2 g
                return (w.view(4, self.hidden, -1)[self.step_order] * self.step_scale).view(w.shape)

            # each pair's input gates, rows gathered (whole rows: a gather across the gate-major layout's rows
            # cost 3x), then gate-major in parts
            row_gates = F.linear(z, step_rows(self.gates_in.weight), step_rows(self.gates_in.bias))  # (B, 4H)
            code_gates = F.linear(self.codes, step_rows(self.gates_code.weight))  # (6, 4H)
            pair_gates = row_gates.index_select(0, row) + code_gates.index_select(0, mode)  # (pairs, 4H)
            o = torch.cat([self._run_lstm(part.view(-1, 4, self.hidden).transpose(0, 1).contiguous(), w_hidden)
                           for part in pair_gates.tensor_split(PAIR_PARTS)], 1)
            pairs = self._gaussian(o, position.index_select(0, row), velocity.index_select(0, row))  # (5, pairs, 25)
            pair_of = torch.cumsum(kept.flatten(), 0).view(b, NUM_MODES) - 1  # each kept (row, mode)'s pair
            source = torch.where(kept, pair_of, pair_of.gather(1, best[:, None]))  # a left-out one: its row's best
            params = pairs.index_select(1, source.flatten()).view(GAUSS_PARAMS, b, NUM_MODES, FUTURE_FRAMES)
            mode_logp = torch.log_softmax(mode_logp.masked_fill(~kept, float("-inf")), -1)
        else:
            gates = gate_major(F.linear(z, self.gates_in.weight, self.gates_in.bias))  # (4, B, H)
            code_gates = gate_major(F.linear(self.codes, self.gates_code.weight))  # (4, 6, H)
            if self.modes_apart:  # (steps, B x 6, frames_per_step * 5)
                o = torch.stack([self._run_lstm(gates + code_gates[:, m, None], w_hidden)
                                 for m in range(NUM_MODES)], 2).flatten(1, 2)
            else:
                o = self._run_lstm((gates[:, :, None] + code_gates[:, None]).flatten(1, 2), w_hidden)
            params = self._gaussian(o, position.repeat_interleave(NUM_MODES, 0),
                                    velocity.repeat_interleave(NUM_MODES, 0)).view(GAUSS_PARAMS, b, NUM_MODES, -1)
        return {
            "mean": params[:2].permute(1, 2, 3, 0).contiguous(),
            "sigma": params[2:4].permute(1, 2, 3, 0).contiguous(),
            "rho": params[4],
            "mode_logp": mode_logp,
            "lat_logp": lat,
            "lon_logp": lon,
        }

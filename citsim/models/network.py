"""One configurable network: CiT, its ablation variants 1-5, PiP and CS-LSTM are settings of it.

Forward pass for T targets and K ego plans (outputs batched as K x T):

1. Track encoders (1D-CNN + LSTM, separate weights per role): the target's
   history, every neighbour's history, and the ego plan, each relative to
   its own reference (a history to the vehicle's current position, the plan
   to the target's constant-velocity path, so it encodes how the plan closes
   in on the target). Histories are encoded once and reused for all K plans.
   With ``track_frame = "flow"`` the histories are seen from a frame that moves
   at the scene's mean current velocity (the traffic's flow), so no input shows
   an absolute speed: a scene and the same scene with every vehicle a constant
   amount faster give the same answer, up to that constant velocity (the
   decoder's constant-velocity prior adds each target's own velocity back).
2. Intention graphs: neighbour encodings in the target-centric grid at their
   current positions (current domain, V^c, one per target), the plan encoding
   at the ego's current position (future domain, V^f, one per plan x target);
   convolutional social pooling gives D = 16 channels on 9 x 5 cells, and the
   target encoding, mapped by a linear layer to one 9 x 5 plane, is the
   (D+1)-th channel (``intention_channel``).
3. Interaction: "cross" (the paper's ICD: M~c = F(Mc, Mf, Mf), M~f = F(Mf, Mc,
   Mc)), "self" (Variant 4: each domain's queries attend to both domains'
   tokens, same parameters) or "none" (flattened graphs), giving I.
4. Intention Influence Evaluation (``use_iie``): s_c = [flat V^c, xi_tar],
   s_f = [flat V^f, xi_tar], (beta1, beta2) = softmax(FC([s_c, s_f])),
   G = [beta1 s_c, beta2 s_f]; Z = [xi_tar, I, G] -> FC -> 64.
5. Fusion (``use_fusion``): every target's Z at its position in the
   ego-centric grid (one grid per scene x plan), the fusion FCN, and the
   target's own cell read back and appended: Z+ = [Z, fused].
6. Maneuver heads and the LSTM (128) Gaussian decoder, which may leave the modes less probable than
   ``min_mode_prob`` undecoded (``citsim.models.decoder``).

The predictor runs the forward as a trace (``citsim.models.traced``): every size comes from a tensor's
shape (``x.shape[0]``, never ``len(x)``, which a trace keeps as a constant) and branches depend only on
the spec.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields

import torch
from torch import nn

from citsim.models.attention import DomainTransform
from citsim.models.batch import FUTURE_TIMES, ModelInput
from citsim.models.decoder import ManeuverDecoder
from citsim.models.encoders import TrackEncoder, leaky
from citsim.models.fusion import FusionFCN
from citsim.models.grid import cell_index, place
from citsim.models.social import SocialPooling
from envs.scene import FRAME_DT

INTERACTIONS = ("none", "self", "cross")
TRACK_FRAMES = ("ground", "flow")  # histories seen from the road, or from a frame moving with the traffic


class SpecError(ValueError):
    """A model specification is inconsistent or names unknown settings."""


@dataclass(frozen=True)
class NetSpec:
    use_current: bool = True  # info(c): neighbours' histories, target-centric grid
    use_future: bool = True  # info(f): the ego plan, target-centric grid
    interaction: str = "cross"  # "none" | "self" (Variant 4) | "cross" (ICD)
    use_iie: bool = True  # Intention Influence Evaluation
    use_fusion: bool = True  # ego-centric grid + FCN
    intention_channel: bool = True  # target encoding as the graphs' (D+1)-th channel (CiT); PiP has none
    conv_dim: int = 32
    enc_dim: int = 64
    grid_embed: int = 32
    grid_dim: int = 16
    pool_rows: int = 3
    attn_dim: int = 32
    heads: int = 2
    trans_dim: int = 16
    intention_dim: int = 64
    dec_hidden: int = 128
    frames_per_step: int = 5  # decoder LSTM steps emit this many frames each (1 = one step per frame)
    sigma_floor_growth: float = 0.0  # m/s: the smallest sigma grows by this per second of horizon
    cell_length_m: float = 4.0  # the 25 x 5 grids' cells along the road (citsim.models.grid)
    cell_width_m: float = 4.0  # ... and across it
    track_frame: str = "ground"  # "ground" | "flow": histories relative to the scene's mean velocity (TRACK_FRAMES)

    def __post_init__(self):
        if self.interaction not in INTERACTIONS:
            raise SpecError(f"interaction {self.interaction!r} unknown; valid: {', '.join(INTERACTIONS)}")
        both = self.use_current and self.use_future
        if self.interaction != "none" and not both:
            raise SpecError(f"interaction {self.interaction!r} needs both use_current and use_future")
        if self.use_iie and not both:
            raise SpecError("use_iie needs both use_current and use_future")
        if self.track_frame not in TRACK_FRAMES:
            raise SpecError(f"track_frame {self.track_frame!r} unknown; valid: {', '.join(TRACK_FRAMES)}")
        if not (self.cell_length_m > 0 and self.cell_width_m > 0):
            raise SpecError(f"grid cells must be positive, got {self.cell_length_m} x {self.cell_width_m} m")

    @property
    def conditional(self) -> bool:
        return self.use_future

    @property
    def cell_m(self) -> tuple[float, float]:
        return self.cell_length_m, self.cell_width_m

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, values: dict) -> NetSpec:
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise SpecError(f"unknown model setting(s) {unknown}; valid: {', '.join(sorted(known))}")
        return cls(**values)


def flow_velocity(velocity: torch.Tensor, agent_mask: torch.Tensor) -> torch.Tensor:
    """(S, 2): the mean current velocity of each scene's tracked vehicles (the frame of ``track_frame = "flow"``)."""
    mask = agent_mask.to(velocity.dtype)[..., None]
    return (velocity * mask).sum(1) / mask.sum(1).clamp(min=1.0)


def relative_tracks(inp: ModelInput, frame: str) -> torch.Tensor:
    """(S, A, 16, 2): every history relative to its vehicle's current position, seen from ``frame``."""
    now = inp.history[..., -1, :]
    own = inp.history - now[..., None, :]
    if frame == "flow":
        frames = inp.history.shape[2]
        ago = (torch.arange(frames, dtype=own.dtype) - (frames - 1)) * FRAME_DT  # -3.0 .. 0 s
        own = own - flow_velocity(inp.velocity, inp.agent_mask)[:, None, None, :] * ago[:, None]
    return own


def _tokens(graph: torch.Tensor) -> torch.Tensor:
    """(P, T, C, H, W) -> (P, T, HW, C): one token per cell."""
    return graph.flatten(3).transpose(2, 3)


class ConditionalNet(nn.Module):
    def __init__(self, spec: NetSpec):
        super().__init__()
        self.spec = s = spec
        self.target_encoder = TrackEncoder(s.conv_dim, s.enc_dim)
        n_graphs = int(s.use_current) + int(s.use_future)
        pool = SocialPooling(s.enc_dim, s.grid_embed, s.grid_dim, s.pool_rows, s.cell_m)
        self.graph_shape = (pool.out_rows, pool.out_cells // pool.out_rows)
        channels = s.grid_dim + int(s.intention_channel)
        graph_size = pool.out_cells * channels
        if s.use_current:
            self.neighbour_encoder = TrackEncoder(s.conv_dim, s.enc_dim)
            self.current_pool = pool
            self.current_channel = nn.Linear(s.enc_dim, pool.out_cells) if s.intention_channel else None
        if s.use_future:
            self.plan_encoder = TrackEncoder(s.conv_dim, s.enc_dim)
            self.future_pool = SocialPooling(s.enc_dim, s.grid_embed, s.grid_dim, s.pool_rows, s.cell_m)
            self.future_channel = nn.Linear(s.enc_dim, pool.out_cells) if s.intention_channel else None
        if s.interaction == "none":
            interaction_size = n_graphs * graph_size
        else:
            self.to_current = DomainTransform(channels, s.attn_dim, s.heads, s.trans_dim)
            self.to_future = DomainTransform(channels, s.attn_dim, s.heads, s.trans_dim)
            interaction_size = 2 * pool.out_cells * s.trans_dim
        context_size = graph_size + s.enc_dim
        if s.use_iie:
            self.influence = nn.Linear(2 * context_size, 2)
        z_size = s.enc_dim + interaction_size + (2 * context_size if s.use_iie else 0)
        self.intention = nn.Linear(z_size, s.intention_dim)
        self.fusion = FusionFCN(s.intention_dim) if s.use_fusion else None
        self.decoder = ManeuverDecoder(s.intention_dim * (2 if s.use_fusion else 1), s.dec_hidden, s.frames_per_step,
                                       s.sigma_floor_growth, modes_apart=s.conditional)

    def _with_channel(self, graph: torch.Tensor, channel: nn.Linear | None, xi: torch.Tensor) -> torch.Tensor:
        if channel is None:
            return graph
        return torch.cat([graph, channel(xi).view(-1, 1, *self.graph_shape)], 1)

    def _current_graph(self, inp: ModelInput, own: torch.Tensor, now: torch.Tensor, xi_tar: torch.Tensor):
        """V^c (T, C, H', W'): neighbours (everyone but the target, the ego included) around each target."""
        ts, ta = inp.target_scene, inp.target_agent
        n_targets, n_slots = ts.shape[0], inp.agent_mask.shape[1]
        mask = inp.agent_mask
        enc = own.new_zeros(*mask.shape, self.spec.enc_dim)
        enc[mask] = self.neighbour_encoder(own[mask])
        valid = mask[ts] & (torch.arange(n_slots)[None] != ta[:, None])
        rel = now[ts] - now[ts, ta][:, None]
        grid_id = torch.arange(n_targets)[:, None].expand(n_targets, n_slots)
        graph = self.current_pool(enc[ts].reshape(n_targets * n_slots, -1), grid_id.reshape(-1),
                                  rel.reshape(-1, 2), valid.reshape(-1), n_targets)
        return self._with_channel(graph, self.current_channel, xi_tar)

    def _future_graph(self, inp: ModelInput, now: torch.Tensor, k: int, xi_tar: torch.Tensor):
        """V^f (K, T, C, H' W'): each plan, relative to the target's constant-velocity path, at the ego's cell,
        as the maps every plan shares (T, C, H' W'), each plan's own cells near the ego's (K, T, C, n) and
        where those are (T, n) (``place`` puts them together). The plans of a target whose grid does not reach
        the ego are not encoded: pooling places no vector off the grid."""
        ts, ta = inp.target_scene, inp.target_agent
        tar_pos, tar_vel = now[ts, ta], inp.velocity[ts, ta]
        times = torch.as_tensor(FUTURE_TIMES, dtype=tar_pos.dtype)
        cv_path = tar_pos[:, None] + tar_vel[:, None] * times[:, None]  # (T, 25, 2)
        ego_rel = now[ts, 0] - tar_pos
        reached = cell_index(ego_rel, self.spec.cell_m)[1]  # (T,)
        rel_plan = inp.plans[ts[reached], :k].transpose(0, 1) - cv_path[reached][None]  # (K, T reached, 25, 2)
        xi_ego = tar_pos.new_zeros(k, ts.shape[0], self.spec.enc_dim)
        xi_ego[:, reached] = self.plan_encoder(rel_plan.flatten(0, 1)).view(k, rel_plan.shape[1], self.spec.enc_dim)
        empty, changed, at = self.future_pool.forward_single(xi_ego, ego_rel)
        shared = empty.expand(ts.shape[0], -1, -1)
        if self.future_channel is not None:
            plane = self.future_channel(xi_tar)  # (T, H' W')
            shared = torch.cat([shared, plane[:, None]], 1)
            changed = torch.cat([changed, plane.gather(1, at)[None, :, None].expand(k, -1, -1, -1)], 2)
        return shared, changed, at

    @staticmethod
    def _on_parts(layer: nn.Linear, parts: list[tuple[torch.Tensor, torch.Tensor | None]]) -> torch.Tensor:
        """``layer`` on the concatenated parts, as a sum of its column blocks times each part (times its factor,
        if any): a part every plan shares is multiplied once, not once per plan, and nothing is concatenated."""
        blocks = torch.split(layer.weight, [part.shape[-1] for part, _ in parts], dim=1)
        out = layer.bias
        for (part, factor), block in zip(parts, blocks):
            term = part @ block.T
            out = out + (term if factor is None else factor * term)
        return out

    def forward(self, inp: ModelInput, min_mode_prob: float = 0.0) -> dict[str, torch.Tensor]:
        """Outputs shaped (K, T, ...): mean (K, T, 6, 25, 2), sigma, rho (K, T, 6, 25), mode_logp (K, T, 6);
        modes less probable than ``min_mode_prob`` left undecoded (``citsim.models.decoder``)."""
        s = self.spec
        k = inp.num_plans if s.conditional else 1
        ts, ta = inp.target_scene, inp.target_agent
        n_targets = ts.shape[0]
        now = inp.history[..., -1, :]
        own = relative_tracks(inp, s.track_frame)
        xi_tar = self.target_encoder(own[ts, ta])
        graphs = []  # (P, T, C, H', W'): P = 1 for the current domain, which every plan shares
        if s.use_current:
            graphs.append(self._current_graph(inp, own, now, xi_tar)[None])
        if s.use_future:
            shared, changed, at = self._future_graph(inp, now, k, xi_tar)
            if s.interaction != "cross" or s.use_iie:  # the whole V^f is needed
                graphs.append(place(shared, changed, at, 3).view(k, n_targets, -1, *self.graph_shape))
        xi = xi_tar[None]
        parts = [(xi, None)]  # Z's inputs in order, each (P, T, width) with a (K, T, 1) factor or None
        if s.interaction == "none":
            parts += [(g.flatten(2), None) for g in graphs]
        elif s.interaction == "cross":  # V^f's tokens the plans share are projected and attended once
            mc, shared, changed = _tokens(graphs[0]), shared.transpose(1, 2), changed.transpose(2, 3)
            parts += [(self.to_current.shared_keys(mc, shared, changed, at).flatten(2), None),
                      (self.to_future.shared_queries(shared, changed, at, mc).flatten(2), None)]
        else:
            mc, mf = _tokens(graphs[0]), _tokens(graphs[1])
            joint = torch.cat([mc.expand_as(mf), mf], 2)
            parts += [(self.to_current(mc, joint).flatten(2), None), (self.to_future(mf, joint).flatten(2), None)]
        if s.use_iie:
            sc, sf = ([g.flatten(2), xi] for g in graphs)  # s_c and s_f as the parts they concatenate
            beta = torch.softmax(self._on_parts(self.influence, [(part, None) for part in sc + sf]), -1)
            parts += [(part, beta[..., :1]) for part in sc] + [(part, beta[..., 1:]) for part in sf]
        z = leaky(self._on_parts(self.intention, parts)).expand(k, n_targets, -1).reshape(k * n_targets, -1)
        tar_pos = now[ts, ta].repeat(k, 1)
        if self.fusion is not None:
            grid_id = (torch.arange(k)[:, None] * inp.agent_mask.shape[0] + ts[None]).reshape(-1)
            z = torch.cat([z, self.fusion(z, grid_id, tar_pos, k * inp.agent_mask.shape[0], s.cell_m)], 1)
        out = self.decoder(z, tar_pos, inp.velocity[ts, ta].repeat(k, 1), min_mode_prob)
        out = {name: v.view(k, n_targets, *v.shape[1:]) for name, v in out.items()}
        if k != inp.num_plans:  # marginal model: the same answer for every plan
            out = {name: v.expand(inp.num_plans, *v.shape[1:]) for name, v in out.items()}
        return out

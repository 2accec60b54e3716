"""The network's forward pass as it was before the speed work (commit 55419b4), kept as the numerics reference.

Every plan gets its own copy of the shared tensors, the future domain is
pooled through the full convolutional grid, attention is one
``scaled_dot_product_attention`` call per direction and the decoder's LSTM
steps are written out gate by gate. It reads the parameters of a
``ConditionalNet``, so both compute with the same weights. The histories' frame
(``track_frame``) is the network's own ``relative_tracks``, a step the speed work left alone.
"""

from __future__ import annotations

import torch
from torch.nn import functional as F

from citsim.models.batch import FUTURE_TIMES, ModelInput
from citsim.models.decoder import GAUSS_PARAMS, RHO_MAX
from citsim.models.encoders import leaky
from citsim.models.grid import gather_from_grid, scatter_to_grid
from citsim.models.network import ConditionalNet, relative_tracks
from citsim.predictors.base import NUM_MODES
from envs.scene import FRAME_DT, FUTURE_FRAMES


def _pool(pool, features, grid_id, rel_xy, valid, n_grids):
    grid = scatter_to_grid(leaky(pool.embed(features)), grid_id, rel_xy, valid, n_grids, pool.cell_m)
    return F.max_pool2d(leaky(pool.conv2(leaky(pool.conv1(grid)))), (pool.pool_rows, 1), ceil_mode=True)


def _attend(transform, query, key_value):
    def split(x):
        b, n, d = x.shape
        return x.view(b, n, transform.heads, d // transform.heads).transpose(1, 2)

    q, k, v = split(transform.q(query)), split(transform.k(key_value)), split(transform.v(key_value))
    attended = F.scaled_dot_product_attention(q, k, v)
    b, _, n, _ = attended.shape
    return leaky(transform.fc(attended.transpose(1, 2).reshape(b, n, -1)))


def _decode(decoder, z, position, velocity):
    b, hidden = z.shape[0], decoder.hidden
    lat = torch.log_softmax(decoder.lateral(z), -1)
    lon = torch.log_softmax(decoder.longitudinal(z), -1)
    mode_logp = (lat[:, :, None] + lon[:, None, :]).reshape(b, NUM_MODES)
    gates_in = (decoder.gates_in(z)[:, None] + decoder.gates_code(decoder.codes)[None]).reshape(b * NUM_MODES, -1)
    h = c = torch.zeros(b * NUM_MODES, hidden)
    states = []
    for _ in range(decoder.steps):
        i, f, g, o = (gates_in + h @ decoder.gates_hidden).chunk(4, 1)
        c = torch.sigmoid(f) * c + torch.sigmoid(i) * torch.tanh(g)
        h = torch.sigmoid(o) * torch.tanh(c)
        states.append(h)
    o = decoder.out(torch.stack(states)).view(decoder.steps, b, NUM_MODES, -1, GAUSS_PARAMS)
    o = o.permute(1, 2, 0, 3, 4).reshape(b, NUM_MODES, FUTURE_FRAMES, GAUSS_PARAMS)
    step = o[..., :2] + (velocity * FRAME_DT)[:, None, None]
    return {"mean": position[:, None, None] + torch.cumsum(step, dim=2),
            "sigma": decoder.sigma_floor + torch.exp(o[..., 2:4]), "rho": RHO_MAX * torch.tanh(o[..., 4]),
            "mode_logp": mode_logp, "lat_logp": lat, "lon_logp": lon}


def _fuse(fusion, grid):
    fine = leaky(fusion.conv(grid))
    return leaky(fusion.up(leaky(fusion.down(fine)))) + fine


def _with_channel(net, graph, channel, xi):
    if channel is None:
        return graph
    return torch.cat([graph, channel(xi).view(-1, 1, *net.graph_shape)], 1)


def reference_forward(net: ConditionalNet, inp: ModelInput) -> dict[str, torch.Tensor]:
    """``net(inp)`` as the network computed it before the speed work."""
    s = net.spec
    k = inp.num_plans if s.conditional else 1
    ts, ta = inp.target_scene, inp.target_agent
    n_targets, n_slots = len(ts), inp.agent_mask.shape[1]
    now = inp.history[..., -1, :]
    own = relative_tracks(inp, s.track_frame)
    xi_tar = net.target_encoder(own[ts, ta])
    xi = xi_tar.repeat(k, 1)
    graphs = []
    if s.use_current:
        mask = inp.agent_mask
        enc = own.new_zeros(*mask.shape, s.enc_dim)
        enc[mask] = net.neighbour_encoder(own[mask])
        valid = mask[ts] & (torch.arange(n_slots)[None] != ta[:, None])
        rel = now[ts] - now[ts, ta][:, None]
        grid_id = torch.arange(n_targets)[:, None].expand(n_targets, n_slots)
        vc = _pool(net.current_pool, enc[ts].reshape(n_targets * n_slots, -1), grid_id.reshape(-1),
                   rel.reshape(-1, 2), valid.reshape(-1), n_targets)
        vc = _with_channel(net, vc, net.current_channel, xi_tar)
        graphs.append(vc[None].expand(k, *vc.shape).reshape(k * n_targets, *vc.shape[1:]))
    if s.use_future:
        tar_pos, tar_vel = now[ts, ta], inp.velocity[ts, ta]
        times = torch.as_tensor(FUTURE_TIMES, dtype=tar_pos.dtype)
        cv_path = tar_pos[:, None] + tar_vel[:, None] * times[:, None]
        rel_plan = inp.plans[ts, :k].transpose(0, 1) - cv_path[None]
        n = k * n_targets
        xi_ego = net.plan_encoder(rel_plan.reshape(n, *rel_plan.shape[2:]))
        ego_rel = (now[ts, 0] - tar_pos).repeat(k, 1)
        vf = _pool(net.future_pool, xi_ego, torch.arange(n), ego_rel, torch.ones(n, dtype=torch.bool), n)
        graphs.append(_with_channel(net, vf, net.future_channel, xi_tar.repeat(k, 1)))
    parts = [xi]
    if s.interaction == "none":
        parts += [g.flatten(1) for g in graphs]
    else:
        mc, mf = (g.flatten(2).transpose(1, 2) for g in graphs)
        keys_c, keys_f = (mf, mc) if s.interaction == "cross" else ((joint := torch.cat([mc, mf], 1)), joint)
        parts += [_attend(net.to_current, mc, keys_c).flatten(1), _attend(net.to_future, mf, keys_f).flatten(1)]
    if s.use_iie:
        sc, sf = (torch.cat([g.flatten(1), xi], 1) for g in graphs)
        beta = torch.softmax(net.influence(torch.cat([sc, sf], 1)), -1)
        parts += [beta[:, :1] * sc, beta[:, 1:] * sf]
    z = leaky(net.intention(torch.cat(parts, 1)))
    tar_pos = now[ts, ta].repeat(k, 1)
    if net.fusion is not None:
        grid_id = (torch.arange(k)[:, None] * inp.agent_mask.shape[0] + ts[None]).reshape(-1)
        grid = scatter_to_grid(z, grid_id, tar_pos, torch.ones(len(z), dtype=torch.bool), k * inp.agent_mask.shape[0],
                               net.spec.cell_m)
        z = torch.cat([z, gather_from_grid(_fuse(net.fusion, grid), grid_id, tar_pos, net.spec.cell_m)], 1)
    out = _decode(net.decoder, z, tar_pos, inp.velocity[ts, ta].repeat(k, 1))
    out = {name: v.view(k, n_targets, *v.shape[1:]) for name, v in out.items()}
    if k != inp.num_plans:
        out = {name: v.expand(inp.num_plans, *v.shape[1:]) for name, v in out.items()}
    return out

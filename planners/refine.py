"""OSQP refinement: each rough plan becomes a smooth, dynamically feasible 25-frame trajectory.

Along the road the motion separates into a longitudinal (x) and a lateral
profile, the latter relative to each candidate's lane-centre line (so a
curved lane such as the exit ramp needs no lateral speed of its own). For each candidate and axis the decision
variables are the 25 future positions relative to the ego's position now;
speed, acceleration and jerk are their finite differences (with the
current speed and acceleration as the known frame 0), so every bound is a
linear constraint and the objective (track the densified rough plan, its
1 Hz waypoints more, penalise acceleration and jerk) is quadratic. Each of
the K x 2 problems is its own small OSQP problem, set up once per candidate
slot and axis: a cycle only updates its linear term and bounds, and
warm-starts it from the previous cycle's solution shifted by the time
elapsed. (One block-diagonal QP for all of them, as before, iterates every
block until the slowest has converged: 5x the time for the same answers
within the tolerance.) A problem identical to one already solved in the
cycle, data and warm start (the lane keeps at different speeds share their
lateral one), takes that one's answer: a third fewer solves. Solving it
again in its own slot could differ only within the tolerance, where that
slot's adaptive step size differs (3 of 405 such duplicates, at most 3 mm).
OSQP's C solver objects are driven directly, without the per-solve work
of its Python wrapper.

The first acceleration lies within a jerk step of the measured one (so a
new plan continues the motion the ego is in instead of jumping to another
acceleration), or of the acceleration bound the measured one lies beyond.
Where that leaves no feasible trajectory (braking close to a standstill) or
OSQP does not converge, that problem is solved again with the first
acceleration free; then "keep the current velocity" is always feasible, as
the speed bounds widen to include the current speed.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np
import scipy.sparse as sp
from osqp import ext_builtin as osqp_c

from envs.plan import ROUGH_FRAME_INDEX, densify, PLAN_TIMES
from envs.scene import FRAME_DT, FUTURE_FRAMES
from planners.config import RefineConfig
from planners.proposal import FRAME_TIMES

INF = 1e20
ACCEPTED = (osqp_c.OSQP_SOLVED, osqp_c.OSQP_SOLVED_INACCURATE)


class RefineError(RuntimeError):
    """OSQP did not solve the refinement problem."""


@dataclass(frozen=True)
class Refined:
    """Smooth trajectories, world frame: each array (K, F, 2)."""

    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    jerk: np.ndarray
    iterations: int  # OSQP iterations, summed over the K x 2 problems


def difference_operators(n: int = FUTURE_FRAMES, dt: float = FRAME_DT):
    """Sparse (n, n) maps from positions (frame 0 = 0) to speeds, accelerations, jerks (frame-0 terms aside)."""
    d1 = sp.eye(n, format="csc") - sp.eye(n, k=-1, format="csc")
    return d1 / dt, (d1 @ d1) / dt ** 2, (d1 @ d1 @ d1) / dt ** 3


def initial_offsets(v0: np.ndarray, a0: np.ndarray, dt: float = FRAME_DT):
    """The parts of accelerations and jerks (B, n) that come from the known speed ``v0`` and acceleration ``a0``."""
    n = FUTURE_FRAMES
    ca, cj = np.zeros((len(v0), n)), np.zeros((len(v0), n))
    ca[:, 0] = -v0 / dt
    cj[:, 0] = -v0 / dt ** 2 - a0 / dt
    cj[:, 1] = v0 / dt ** 2
    return ca, cj


class TrajectoryRefiner:
    """One OSQP problem for up to ``max_candidates`` x 2 axes; ``refine`` solves it for a cycle."""

    def __init__(self, config: RefineConfig, max_candidates: int):
        self.config = config
        self.max_candidates = max_candidates
        n = FUTURE_FRAMES
        self._dv, self._da, self._dj = difference_operators()
        self._da_dense, self._dj_dense = self._da.toarray(), self._dj.toarray()  # for the linear term, each cycle
        frame_weight = np.zeros(n)
        frame_weight[ROUGH_FRAME_INDEX] = 1.0
        self._track = []  # per axis: (n,) weights on (z - r)^2
        a_axis = sp.vstack([self._dv, self._da, self._dj], format="csc")
        a_axis.sort_indices()  # OSQP takes sorted CSC indices
        self._blocks = 2 * max_candidates
        self._solvers = []  # block b = axis * max_candidates + candidate slot
        for axis in range(2):
            track = config.track_weight[axis] + config.waypoint_weight[axis] * frame_weight
            self._track.append(track)
            p = 2.0 * (sp.diags(track) + config.acc_weight[axis] * (self._da.T @ self._da)
                       + config.jerk_weight[axis] * (self._dj.T @ self._dj))
            upper_p = sp.triu(p, format="csc")
            upper_p.sort_indices()
            for _ in range(max_candidates):
                self._solvers.append(osqp_c.OSQPSolver(osqp_c.CSC(upper_p), np.zeros(n), osqp_c.CSC(a_axis),
                                                       -np.full(3 * n, INF), np.full(3 * n, INF), 3 * n, n,
                                                       self._settings(config)))
        # the last cycle: (time, key -> row, absolute solutions (rows, 2, n)), or None
        self._previous: tuple[float, dict[int, int], np.ndarray] | None = None
        self._zero_duals = np.zeros(3 * n)
        self.relaxed = False  # whether the last cycle had to free the first acceleration of any problem

    @staticmethod
    def _settings(config: RefineConfig):
        settings = osqp_c.OSQPSettings()
        osqp_c.osqp_set_default_settings(settings)
        settings.eps_abs = settings.eps_rel = config.eps
        settings.max_iter, settings.scaling = config.max_iter, config.scaling
        settings.polishing, settings.verbose, settings.warm_starting = False, False, True
        return settings

    def _bounds(self, v0_lon: float, v0_lat: np.ndarray, a0: np.ndarray, emergency: np.ndarray,
                continuous: bool) -> tuple[np.ndarray, np.ndarray]:
        """Lower/upper bounds (blocks, 3, n) on speed, acceleration, jerk, before the frame-0 offsets.

        ``v0_lat`` (max_candidates,): each candidate's lateral speed now, relative to its reference line;
        ``a0`` (blocks,): the acceleration now; ``emergency`` (max_candidates,): candidates allowed the
        emergency deceleration and jerk; ``continuous``: whether the first acceleration is held within a
        jerk step of ``a0``.
        """
        c, n, kmax = self.config, FUTURE_FRAMES, self.max_candidates
        lower, upper = np.empty((2, kmax, 3)), np.empty((2, kmax, 3))
        jerk = np.where(emergency, c.emergency_max_lon_jerk, c.max_lon_jerk)
        lower[0] = np.stack([np.zeros(kmax), np.where(emergency, c.emergency_min_lon_acc, c.min_lon_acc), -jerk], 1)
        upper[0] = np.stack([np.full(kmax, max(c.max_speed_mps, v0_lon)), np.full(kmax, c.max_lon_acc), jerk], 1)
        vy = np.maximum(c.max_lat_speed, np.abs(v0_lat))
        lower[1] = np.stack([-vy, np.full(kmax, -c.max_lat_acc), np.full(kmax, -c.max_lat_jerk)], axis=1)
        upper[1] = np.stack([vy, np.full(kmax, c.max_lat_acc), np.full(kmax, c.max_lat_jerk)], axis=1)
        lower = np.repeat(lower.reshape(self._blocks, 3, 1), n, axis=2)
        upper = np.repeat(upper.reshape(self._blocks, 3, 1), n, axis=2)
        lower[:, 2, 0], upper[:, 2, 0] = -INF, INF  # the first frame's jerk: through the first acceleration
        if continuous:
            acc_lo, acc_hi, step = lower[:, 1, 0], upper[:, 1, 0], upper[:, 2, 1] * FRAME_DT
            lower[:, 1, 0] = np.maximum(acc_lo, np.minimum(a0, acc_hi) - step)
            upper[:, 1, 0] = np.minimum(acc_hi, np.maximum(a0, acc_lo) + step)
        return lower, upper

    def refine(self, rough: np.ndarray, keys: np.ndarray, position: np.ndarray, velocity: np.ndarray,
               acceleration: np.ndarray, time_s: float,
               reference_line: Callable[[np.ndarray], np.ndarray] | None = None,
               emergency: np.ndarray | None = None) -> Refined:
        """Smooth trajectories for rough plans (K, 5, 2) from the ego's state (world frame).

        Longitudinal acceleration and jerk stay within the comfort bounds, except for the candidates
        flagged in ``emergency`` (K,), which get the emergency limits.

        ``reference_line`` maps world x (K, n + 1; column 0 = now) to each candidate's lane-centre y;
        the lateral profile and its bounds are then relative to that line (so the ego may follow a
        curved lane, e.g. the exit ramp). Without it, lateral means world y.
        """
        k = len(rough)
        if not 1 <= k <= self.max_candidates:
            raise ValueError(f"refine takes 1..{self.max_candidates} plans, got {k}")
        c, n, kmax, dt = self.config, FUTURE_FRAMES, self.max_candidates, FRAME_DT
        ref, _ = densify(rough, PLAN_TIMES, np.broadcast_to(position, (k, 2)), np.broadcast_to(velocity, (k, 2)),
                         FRAME_TIMES)
        ref = np.concatenate([ref, np.repeat(ref[:1], kmax - k, axis=0)]) - position  # pad with copies of plan 0
        rise = np.zeros((kmax, n))  # each reference line's y since now
        if reference_line is not None:
            xs = position[0] + np.concatenate([np.zeros((k, 1)), ref[:k, :, 0]], axis=1)
            line = np.asarray(reference_line(xs), dtype=np.float64)
            rise[:k] = line[:, 1:] - line[:, :1]
        ref[..., 1] -= rise
        r = ref.transpose(2, 0, 1).reshape(self._blocks, n)  # block b = axis * kmax + candidate
        v0_lat = velocity[1] - rise[:, 0] / dt
        a0 = np.concatenate([np.full(kmax, acceleration[0]), acceleration[1] - (rise[:, 1] - 2 * rise[:, 0]) / dt ** 2])
        a0 = np.clip(a0, np.repeat([c.emergency_min_lon_acc, -c.max_lat_acc], kmax),
                     np.repeat([c.max_lon_acc, c.max_lat_acc], kmax))
        v0 = np.concatenate([np.full(kmax, velocity[0]), v0_lat])
        ca, cj = initial_offsets(v0, a0)
        track = np.repeat(np.stack(self._track), kmax, axis=0)
        acc_w = np.repeat(c.acc_weight, kmax)[:, None]
        jerk_w = np.repeat(c.jerk_weight, kmax)[:, None]
        q = -2.0 * track * r + 2.0 * acc_w * (ca @ self._da_dense) + 2.0 * jerk_w * (cj @ self._dj_dense)
        flagged = np.zeros(kmax, dtype=bool)
        if emergency is not None:
            flagged[:k] = emergency
        offsets = np.stack([np.zeros_like(ca), ca, cj], axis=1)  # speeds have no frame-0 offset (z_0 = 0)
        warm = self._warm_start(r, rise, keys, position, time_s).reshape(self._blocks, n)
        lower, upper = ((bound - offsets).reshape(self._blocks, 3 * n)
                        for bound in self._bounds(float(velocity[0]), v0_lat, a0, flagged, True))
        problems = np.concatenate([q, lower, upper, warm], axis=1)  # each block's data and warm start
        solution, iterations = np.empty((self._blocks, n)), 0
        solved: dict[bytes, int] = {}  # a problem's data and warm start -> the block that solved it
        self.relaxed = False
        for b in (axis * kmax + i for axis in range(2) for i in range(k)):  # the padding slots stay unsolved
            problem = problems[b].tobytes()
            if problem in solved:  # the same problem (lane keeps share their lateral one): the same answer
                solution[b] = solution[solved[problem]]
                continue
            solved[problem] = b
            solver = self._solvers[b]
            solver.update_data_vec(q=q[b], l=lower[b], u=upper[b])
            solver.warm_start(warm[b], self._zero_duals)
            solver.solve()  # a failed solve is reported through its status
            info = solver.info
            iterations += info.iter
            if info.status_val not in ACCEPTED:  # again with the first acceleration free
                free_lower, free_upper = self._bounds(float(velocity[0]), v0_lat, a0, flagged, False)
                solver.update_data_vec(q=None, l=(free_lower[b] - offsets[b]).ravel(),
                                       u=(free_upper[b] - offsets[b]).ravel())
                solver.warm_start(warm[b], self._zero_duals)
                solver.solve()
                info = solver.info
                iterations += info.iter
                self.relaxed = True
            if info.status_val not in ACCEPTED:
                raise RefineError(f"OSQP: {info.status} after {info.iter} iterations")
            solution[b] = solver.solution.x
        z = solution.reshape(2, kmax, n)[:, :k].transpose(1, 2, 0).copy()  # (K, n, 2) relative positions
        z[..., 1] += rise[:k]
        self._remember(z + position, keys, time_s)
        a_start = np.clip(acceleration, [c.emergency_min_lon_acc, -c.max_lat_acc], [c.max_lon_acc, c.max_lat_acc])
        return self._derivatives(z, position, velocity, a_start, iterations)

    def _warm_start(self, r: np.ndarray, rise: np.ndarray, keys: np.ndarray, position: np.ndarray,
                    time_s: float) -> np.ndarray:
        """The previous solution of each candidate, shifted to now; the reference where there is none."""
        x0 = r.reshape(2, self.max_candidates, FUTURE_FRAMES).copy()
        if self._previous is None:
            return x0
        then, rows, absolute = self._previous
        shift = int(round((time_s - then) / FRAME_DT))
        found = [(i, rows[int(key)]) for i, key in enumerate(keys) if int(key) in rows]
        if not found or not 0 < shift < FUTURE_FRAMES:
            return x0
        now, before = np.array(found).T
        previous = absolute[before]  # (m, 2, n)
        step = previous[:, :, -1:] - previous[:, :, -2:-1]
        extension = previous[:, :, -1:] + step * np.arange(1, shift + 1)
        shifted = np.concatenate([previous[:, :, shift:], extension], axis=2) - position[:, None]
        shifted[:, 1] -= rise[now]
        x0[:, now] = shifted.transpose(1, 0, 2)
        return x0

    def _remember(self, absolute: np.ndarray, keys: np.ndarray, time_s: float) -> None:
        self._previous = (time_s, {int(key): i for i, key in enumerate(keys)}, absolute.transpose(0, 2, 1).copy())

    def _derivatives(self, z: np.ndarray, position, velocity, a0, iterations: int) -> Refined:
        """Finite-difference speed, acceleration and jerk of relative positions z (K, n, 2)."""
        dt = FRAME_DT
        prev = np.concatenate([np.zeros_like(z[:, :1]), z[:, :-1]], axis=1)
        vel = (z - prev) / dt
        acc = (vel - np.concatenate([np.broadcast_to(velocity, vel[:, :1].shape), vel[:, :-1]], axis=1)) / dt
        jerk = (acc - np.concatenate([np.broadcast_to(a0, acc[:, :1].shape), acc[:, :-1]], axis=1)) / dt
        return Refined(z + position, vel, acc, jerk, iterations)

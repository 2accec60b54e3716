"""The cost of a refined trajectory against predicted traffic, built once in CasADi.

The cost is one symbolic expression over matrices (candidates x frames for
the ego, rows = candidate x vehicle x mode for the predictions), compiled
to a ``casadi.Function`` for a given padded vehicle count, with a second
Function for its gradient with respect to the ego's positions. All
candidates are evaluated in one call.

Terms (per candidate):
- risk: the worst frame's probability that the ego's footprint overlaps any
  vehicle, from each mode's Gaussian (the probability that the other's
  centre lies in the Minkowski sum of both footprints, x and y treated as
  independent), mixed over modes by their probabilities and combined over
  vehicles as 1 - prod(1 - p); in the cost each frame counts with a weight
  exp(-t / tau), since later frames are replanned before they come (the
  undiscounted worst frame is reported and bounds the fallback); a frame whose
  footprint runs into the end of its lane (the obstacle there) or off the
  road's edges counts as a certain collision;
- ttc: squared intrusion into a time-to-collision buffer (closing speed x
  horizon minus bumper gap) against every mode's mean, for vehicles on the
  ego's path ahead (and, discounted, behind);
- progress, speed: distance covered (up to the desired speed's), shortfall
  below the desired speed, excess over the limit;
- comfort: accelerations and jerks, heavily above nuPlan's comfort bounds;
- lane, road, route: distance from the target lane's centre (in half lane
  widths of the road), frames off the drivable road, lanes between the final
  lane and the goal lanes.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np
import scipy.sparse as sp

from citsim.predictors.base import NUM_MODES, Prediction
from envs.road import RoadLayout
from envs.scene import FRAME_DT, FUTURE_FRAMES, Scene
from planners.config import CostConfig

TERMS = ("risk", "ttc", "progress", "speed", "comfort", "lane", "road", "route")
# nuPlan's comfort bounds (m/s^2, m/s^3): lon acc in [-4.05, 2.40], |lat acc| <= 4.89, |jerk| <= 8.37, |lon jerk| <= 4.13
COMFORT_BOUNDS = {"min_lon_acc": -4.05, "max_lon_acc": 2.40, "max_lat_acc": 4.89, "max_jerk": 8.37,
                  "max_lon_jerk": 4.13}
HORIZON_S = FUTURE_FRAMES * FRAME_DT
FAR_M = 1e4  # padding rows sit this far away
VEHICLE_BUCKET = 8  # vehicle counts are padded to a multiple of this (one compiled Function per size)
MODE_BUCKETS = (1, 3, NUM_MODES)  # the most probable modes kept per vehicle, rounded up to one of these
MODE_MIN_PROB = 1e-3  # a mode less likely than this weighs 0 (the rest renormalised); predictors need not decode it


@dataclass(frozen=True)
class Scores:
    total: np.ndarray  # (K,)
    terms: np.ndarray  # (K, len(TERMS)) unweighted
    weighted: np.ndarray  # (K, len(TERMS)) each term times its weight (they sum to total)
    risk: np.ndarray  # (K,) worst-frame collision probability
    min_ttc_s: np.ndarray  # (K,) smallest time to collision against likely modes (inf: none)


def _relu(x):
    return ca.fmax(x, 0)


def _fold(columns, op):
    """Reduce the columns of a matrix expression with ``op`` (fmax / fmin)."""
    out = columns[:, 0]
    for f in range(1, columns.shape[1]):
        out = op(out, columns[:, f])
    return out


class _Compiled:
    """A cost Function with its gradient, evaluated through preallocated buffers (no per-call conversion)."""

    def __init__(self, cost: ca.Function, gradient: ca.Function):
        self.cost, self.gradient = cost, gradient
        self._buffer, self._eval = cost.buffer()
        self._args = [np.zeros(cost.nnz_in(i)) for i in range(cost.n_in())]
        self._res = [np.zeros(cost.nnz_out(i)) for i in range(cost.n_out())]
        for i, array in enumerate(self._args):
            self._buffer.set_arg(i, memoryview(array))
        for i, array in enumerate(self._res):
            self._buffer.set_res(i, memoryview(array))

    def __call__(self, values: list[np.ndarray]) -> list[np.ndarray]:
        for array, value in zip(self._args, values):
            array[:] = np.ravel(value, order="F")  # CasADi matrices are column-major
        self._eval()
        return [r.reshape(self.cost.size_out(i), order="F").copy() for i, r in enumerate(self._res)]


class CostModel:
    """Compiled cost and gradient Functions for ``max_candidates`` candidates, cached by (vehicles, modes)."""

    def __init__(self, config: CostConfig, max_candidates: int):
        self.config = config
        self.max_candidates = max_candidates
        self._compiled: dict[tuple[int, int], _Compiled] = {}

    def compiled(self, shape: tuple[int, int]) -> _Compiled:
        """The compiled cost for (padded vehicles, modes), built on first use."""
        if shape not in self._compiled:
            self._compiled[shape] = _Compiled(*self._build(*shape))
        return self._compiled[shape]

    def warm_up(self, max_vehicles: int, modes: tuple[int, ...] = MODE_BUCKETS) -> None:
        """Compile the cost now for every padded vehicle count up to ``max_vehicles`` and each mode count."""
        for n in range(VEHICLE_BUCKET, padded(max_vehicles) + 1, VEHICLE_BUCKET):
            for m in modes:
                self.compiled((n, m))

    def _build(self, n: int, m: int) -> tuple[ca.Function, ca.Function]:
        c, w = self.config, self.config.weights
        k, f = self.max_candidates, FUTURE_FRAMES
        rows = k * n * m
        X, Y, LANE_Y, OFFROAD = (ca.MX.sym(s, k, f) for s in ("x", "y", "lane_y", "offroad"))
        MX, MY, SX, SY, VO = (ca.MX.sym(s, rows, f) for s in ("mean_x", "mean_y", "sigma_x", "sigma_y", "vel_x"))
        W, HL, HW = (ca.MX.sym(s, rows, 1) for s in ("weight", "half_length", "half_width"))
        ROUTE = ca.MX.sym("route", k, 1)
        START = ca.MX.sym("start", 1, 4)  # ego vx, vy, ax, ay now
        SPEED = ca.MX.sym("speed", 1, 2)  # desired speed, speed limit
        LANE_W = ca.MX.sym("lane_width", 1, 1)  # the road's, m
        inputs = [X, Y, START, MX, MY, SX, SY, VO, W, HL, HW, LANE_Y, OFFROAD, ROUTE, SPEED, LANE_W]
        names = ["x", "y", "start", "mean_x", "mean_y", "sigma_x", "sigma_y", "vel_x", "weight", "half_length",
                 "half_width", "lane_y", "offroad", "route", "speed", "lane_width"]

        spread = ca.DM(sp.kron(sp.eye(k), np.ones((n * m, 1)), format="csc"))  # (rows, K): candidate -> rows
        by_vehicle = ca.DM(sp.kron(sp.eye(k * n), np.ones((1, m)), format="csc"))  # (K*N, rows)
        by_candidate = ca.DM(sp.kron(sp.eye(k), np.ones((1, n)), format="csc"))  # (K, K*N)
        ones_k = ca.DM.ones(k, 1)

        def diff(series, first):
            return (series - ca.horzcat(first, series[:, :-1])) / FRAME_DT

        vx, vy = diff(X, ca.DM.zeros(k, 1)), diff(Y, ca.DM.zeros(k, 1))
        ax, ay = diff(vx, START[0] * ones_k), diff(vy, START[1] * ones_k)
        jx, jy = diff(ax, START[2] * ones_k), diff(ay, START[3] * ones_k)
        speed = ca.sqrt(vx ** 2 + vy ** 2 + 1e-6)

        # collision probability: Gaussian mass of each mode inside the Minkowski box around the ego
        dx, dy = MX - ca.mtimes(spread, X), MY - ca.mtimes(spread, Y)
        hl, hw = ca.repmat(HL, 1, f), ca.repmat(HW, 1, f)
        root2 = np.sqrt(2.0)
        px = 0.5 * (ca.erf((hl - dx) / (root2 * SX)) - ca.erf((-hl - dx) / (root2 * SX)))
        py = 0.5 * (ca.erf((hw - dy) / (root2 * SY)) - ca.erf((-hw - dy) / (root2 * SY)))
        overlap = ca.mtimes(by_vehicle, ca.repmat(W, 1, f) * px * py)  # (K*N, F) mixed over modes
        survive = ca.mtimes(by_candidate, ca.log(1 - ca.fmin(overlap, 1 - 1e-9)))
        frame_risk = 1 - ca.exp(survive) * (1 - OFFROAD)  # (K, F): the lane end and the road edges are certain
        risk = _fold(frame_risk, ca.fmax)
        discount = ca.repmat(ca.DM(np.exp(-np.arange(1, f + 1) * FRAME_DT / c.risk_time_constant_s)).T, k, 1)
        discounted_risk = _fold(frame_risk * discount, ca.fmax)

        # time to collision against every mode's mean, for vehicles on the ego's path
        on_path = 0.5 * (1 + ca.tanh((hw + c.lateral_margin_m - ca.fabs(dy)) / 0.5))  # smooth step, no overflow
        ahead = dx > 0
        closing = ca.sign(dx) * (ca.mtimes(spread, vx) - VO)
        gap = ca.fabs(dx) - hl
        intrusion = _relu(closing * c.ttc_horizon_s - gap)
        factor = c.ttc_rear_factor + (1 - c.ttc_rear_factor) * ahead
        ttc = ca.sum2(ca.mtimes(spread.T, ca.repmat(W, 1, f) * factor * on_path * intrusion ** 2)) / f
        likely = ca.repmat(W > 0.1, 1, f) * (on_path > 0.5) * ahead * (closing > 0.1)
        row_ttc = ca.if_else(likely, _relu(gap) / ca.fmax(closing, 0.1), 1e9)
        row_min = _fold(row_ttc, ca.fmin)
        min_ttc = ca.vertcat(*[ca.mmin(row_min[i * n * m:(i + 1) * n * m]) for i in range(k)])

        desired, limit = SPEED[0], SPEED[1]
        progress = -ca.fmin(X[:, -1], desired * HORIZON_S) / (desired * HORIZON_S)  # no reward beyond desired
        shortfall = ca.sum2((_relu(desired - speed) / desired) ** 2) / f
        excess = ca.sum2((_relu(speed - limit) / limit) ** 2) / f
        b = COMFORT_BOUNDS
        smooth = (ax / b["max_lon_acc"]) ** 2 + (ay / b["max_lat_acc"]) ** 2 + 0.25 * (jx / b["max_lon_jerk"]) ** 2 \
            + 0.25 * (jy / b["max_jerk"]) ** 2
        violation = _relu(b["min_lon_acc"] - ax) ** 2 + _relu(ax - b["max_lon_acc"]) ** 2 \
            + _relu(ca.fabs(ay) - b["max_lat_acc"]) ** 2 + 0.1 * _relu(ca.fabs(jx) - b["max_lon_jerk"]) ** 2
        comfort = ca.sum2(smooth + 2 * violation) / f
        ramp = ca.DM(np.arange(1, f + 1) / f).T
        lane = ca.sum2(ca.repmat(ramp, k, 1) * ((Y - LANE_Y) / (LANE_W / 2)) ** 2) / f
        road = ca.sum2(OFFROAD) / f
        terms = ca.horzcat(discounted_risk, ttc, progress, shortfall + 4 * excess, comfort, lane, road, ROUTE)
        weights = ca.DM([[getattr(w, t) for t in TERMS]])
        total = ca.mtimes(terms, weights.T)
        cost = ca.Function("cost", inputs, [total, terms, risk, min_ttc], names,
                           ["total", "terms", "risk", "min_ttc"])
        gradient = ca.Function("cost_gradient", inputs, [ca.gradient(ca.sum1(total), X),
                                                         ca.gradient(ca.sum1(total), Y)], names, ["d_x", "d_y"])
        return cost, gradient

    def inputs(self, scene: Scene, positions: np.ndarray, velocity0: np.ndarray, acceleration0: np.ndarray,
               prediction: Prediction, lane_y: np.ndarray, offroad: np.ndarray, route: np.ndarray,
               desired_speed: float, speed_limit: float, lane_width: float) -> tuple[list[np.ndarray], tuple[int, int]]:
        """Numeric inputs of the cost Functions, padded; returns them and their (vehicles, modes) shape.

        ``positions`` (K, F, 2), ``lane_y`` (K, F) world; ``prediction`` relative to ``scene.origin``;
        ``lane_width``: the road's (``RoadLayout.lane_width``), the lane term's unit.
        """
        kk, f = len(positions), FUTURE_FRAMES
        k = self.max_candidates
        if not 1 <= kk <= k:
            raise ValueError(f"the cost takes 1..{k} candidates, got {kk}")
        targets = prediction.targets
        nn = len(targets)
        n = padded(nn)
        pm, pmean, psigma = top_modes(prediction)
        m = pm.shape[-1]

        def pad_k(a, fill):
            return np.concatenate([a, np.full((k - kk, *a.shape[1:]), fill, a.dtype)]).astype(np.float64)

        rel = positions - scene.origin
        ego_len, ego_wid = float(scene.length[0]), float(scene.width[0])
        mean = np.full((k, n, m, f, 2), FAR_M)
        sigma = np.ones((k, n, m, f, 2))
        vel = np.zeros((k, n, m, f))
        weight = np.zeros((k, n, m))
        mean[:kk, :nn], sigma[:kk, :nn] = pmean, psigma
        now = scene.current[targets, :2]  # (N, 2)
        previous = np.concatenate([np.broadcast_to(now[None, :, None, None, 0], (kk, nn, m, 1)),
                                   pmean[..., :-1, 0]], axis=-1)
        vel[:kk, :nn] = (pmean[..., 0] - previous) / FRAME_DT
        weight[:kk, :nn] = pm
        half_len = np.zeros((k, n, m))
        half_wid = np.zeros((k, n, m))
        half_len[:, :nn] = ((ego_len + scene.length[targets]) / 2)[None, :, None]
        half_wid[:, :nn] = ((ego_wid + scene.width[targets]) / 2)[None, :, None]
        rows = k * n * m
        flat = [x.reshape(rows, f) for x in (mean[..., 0], mean[..., 1], np.maximum(sigma[..., 0], 1e-3),
                                               np.maximum(sigma[..., 1], 1e-3), vel)]
        start = np.concatenate([velocity0, acceleration0])[None]
        values = [pad_k(rel[..., 0], 0.0), pad_k(rel[..., 1], 0.0), start, *flat,
                  weight.reshape(rows, 1), half_len.reshape(rows, 1), half_wid.reshape(rows, 1),
                  pad_k(lane_y - scene.origin[1], 0.0), pad_k(offroad, 0.0), pad_k(route[:, None], 0.0),
                  np.array([[desired_speed, speed_limit]]), np.array([[lane_width]])]
        return values, (n, m)

    def evaluate(self, values: list[np.ndarray], shape: tuple[int, int], count: int) -> Scores:
        """Run the compiled cost on ``inputs()``'s values; keeps the first ``count`` candidates."""
        total, terms, risk, min_ttc = self.compiled(shape)(values)
        ttc = min_ttc[:count, 0]
        weights = np.array([getattr(self.config.weights, t) for t in TERMS])
        return Scores(total[:count, 0], terms[:count], terms[:count] * weights, risk[:count, 0],
                      np.where(ttc >= 1e8, np.inf, ttc))

    def gradient(self, values: list[np.ndarray], shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
        """d total / d x and d y of every candidate's positions, (K, F) each."""
        gx, gy = self.compiled(shape).gradient(*values)
        return np.asarray(gx), np.asarray(gy)


def padded(vehicles: int) -> int:
    """The vehicle count a compiled cost is built for: a multiple of VEHICLE_BUCKET."""
    return max(VEHICLE_BUCKET, -(-vehicles // VEHICLE_BUCKET) * VEHICLE_BUCKET)


def kept_modes(prob: np.ndarray) -> int:
    """m: the most modes any candidate x vehicle of ``prob`` (K, N, M) holds above MODE_MIN_PROB, rounded up to
    MODE_BUCKETS (1 when there are no rows)."""
    needed = int((prob >= MODE_MIN_PROB).sum(axis=-1).max()) if prob.size else 1
    return next(b for b in MODE_BUCKETS if b >= max(needed, 1))


def mode_weights(prob: np.ndarray) -> np.ndarray:
    """The weights the cost gives the modes of ``prob`` (K, N, M), every predictor's alike: 0 below MODE_MIN_PROB,
    the others' probabilities renormalised to sum 1 (a row always holds one mode of at least 1 / M)."""
    kept = np.where(prob >= MODE_MIN_PROB, prob.astype(np.float64), 0.0)
    return kept / kept.sum(axis=-1, keepdims=True)


def top_modes(prediction: Prediction) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Weights (K, N, m; ``mode_weights``), means and sigmas (K, N, m, F, 2) of each vehicle's m most probable
    modes (m: ``kept_modes``)."""
    prob = mode_weights(prediction.mode_prob)
    m = kept_modes(prob)
    order = np.argsort(-prob, axis=-1, kind="stable")[..., :m]
    k, n, modes = prob.shape
    rows = (np.arange(k * n)[:, None] * modes + order.reshape(k * n, m)).ravel()  # whole (F, 2) blocks

    def pick(a: np.ndarray) -> np.ndarray:
        return a.reshape(k * n * modes, *a.shape[3:])[rows].reshape(k, n, m, *a.shape[3:])

    return np.take_along_axis(prob, order, axis=-1), pick(prediction.mean), pick(prediction.sigma)


def road_inputs(layout: RoadLayout, positions: np.ndarray, target_lane: np.ndarray, ego_length: float,
                goal_lanes: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per candidate: target-lane centre y (K, F), off-road flags (K, F), lanes from the goal at the end (K,).

    Lanes from the goal count whole lanes, less the share of a lane width (at most half) by which the
    final position lies off its lane's centre towards the goal: a lean is a step along the route.
    """
    x, y = positions[..., 0], positions[..., 1]
    lane_y = np.stack([layout.lane_centre_y(int(lane), x[i]) for i, lane in enumerate(target_lane)])
    lanes = np.arange(layout.main_lanes + 1)
    centres = np.stack([layout.lane_centre_y(int(lane), x) for lane in lanes])  # (L, K, F)
    nearest = np.argmin(np.abs(centres - y), axis=0)
    distance = np.take_along_axis(np.abs(centres - y), nearest[None], axis=0)[0]
    front = x + ego_length / 2 + layout.lane_end_clearance_m  # where the front meets an ending lane's obstacle
    exists = np.array([layout.lane_exists(int(lane), float(xf)) for lane, xf in zip(nearest.ravel(), front.ravel())])
    offroad = (distance > layout.lane_width / 2 + 0.5) | ~exists.reshape(x.shape)
    final = nearest[:, -1]
    rows = np.arange(len(final))
    offsets = final[:, None] - goal_lanes[None]
    to_goal = offsets[rows, np.argmin(np.abs(offsets), axis=1)]
    towards = final - np.sign(to_goal)  # the next lane on the way (itself if there)
    here, there = centres[final, rows, -1], centres[towards, rows, -1]
    lean = np.clip((y[:, -1] - here) * np.sign(there - here) / layout.lane_width, 0.0, 0.5)
    lanes_left = np.abs(to_goal).astype(np.float64)
    route = np.where(lanes_left > 0, lanes_left - lean, 0.0)
    return lane_y, offroad.astype(np.float64), route


def goal_lanes(layout: RoadLayout) -> np.ndarray:
    """Lane numbers the ego should end up in: main lanes after a merge, the exit lane on an exit."""
    if layout.merge_lane_end_x is not None:
        return np.arange(layout.main_lanes)
    if layout.exit_x is not None:
        return np.array([layout.main_lanes])
    return np.arange(layout.main_lanes)

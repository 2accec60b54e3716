"""Reference planners that bound the benchmark: the IDM/MOBIL ego, and the oracle.

- ``idm``: highway-env's IDM/MOBIL driver drives the ego (``envs.ego.ReferenceEgo``);
  no candidates, no prediction. The runner makes its Episode with ``ego="idm"``.
- ``oracle``: the shared planner with privileged "predictions": for every
  candidate it clones the simulator (``World.clone()``), lets the tracker
  follow that candidate's refined trajectory (what the ego would execute)
  for 5 s and reads off how every vehicle truly responds. The upper bound
  of what a conditional predictor can give.
- ``oracle_marginal``: the same planner with a perfect *marginal* predictor:
  one rollout per cycle of a fixed ego plan (lane keep at the current speed),
  the same true future for every candidate. The gap between the two oracles is
  what conditional prediction can buy in a scenario.
"""

from __future__ import annotations

import numpy as np

from citsim.predictors.base import (MIN_SIGMA, NUM_MODES, ConstantVelocity, Prediction, Predictor, check_inputs,
                                    check_min_mode_prob, mode_index)
from envs.plan import PLAN_TIMES, PLAN_WAYPOINTS, Plan
from envs.scene import FUTURE_FRAMES, Scene
from envs.world import World, step_frames
from planners.proposal import FRAME_TIMES

IDM_EGO_KIND = "idm"
ORACLE_SIGMA_M = 0.3  # the tracker's execution differs slightly between cycles; keep a small spread


class OracleResponses(Predictor):
    """A "predictor" that rolls each plan out in a clone of the episode's world.

    Privileged: it answers for every vehicle (``area = None``) and with one mode.
    """

    name = "oracle"
    conditional = True
    area = None
    num_modes = 1

    def __init__(self, episode, sigma_m: float = ORACLE_SIGMA_M):
        self.episode = episode
        self.sigma_m = sigma_m

    def predict(self, scene: Scene, plans: np.ndarray, targets: np.ndarray | None = None, *,
                min_mode_prob: float = 0.0) -> Prediction:
        """The responses to rough plans (K, 5, 2), relative to the Scene's origin (one mode: ``min_mode_prob``
        leaves nothing out)."""
        return self._rollout(scene, check_inputs(scene, plans, min_mode_prob), PLAN_TIMES, targets)

    def predict_trajectories(self, scene: Scene, trajectories: np.ndarray, targets: np.ndarray | None = None, *,
                             min_mode_prob: float = 0.0) -> Prediction:
        """The responses to dense 5 Hz trajectories (K, 25, 2), relative to the Scene's origin."""
        check_min_mode_prob(min_mode_prob)
        trajectories = np.asarray(trajectories, dtype=np.float64)
        if trajectories.shape[1:] != (FUTURE_FRAMES, 2) or not np.all(np.isfinite(trajectories)):
            raise ValueError(f"trajectories must be finite (K, {FUTURE_FRAMES}, 2), got {trajectories.shape}")
        return self._rollout(scene, trajectories, FRAME_TIMES, targets)

    def _rollout(self, scene: Scene, plans: np.ndarray, times: np.ndarray, targets: np.ndarray | None) -> Prediction:
        targets = np.arange(1, scene.num_agents) if targets is None else np.asarray(targets)
        mean = rollout(self.episode.world, scene, plans, times, targets)
        k, n = mean.shape[:2]
        full = np.repeat(mean[:, :, None], NUM_MODES, axis=2).astype(np.float32)
        sigma = np.full(full.shape, max(self.sigma_m, MIN_SIGMA), np.float32)
        prob = np.zeros((k, n, NUM_MODES), np.float32)
        prob[..., mode_index(0, 0)] = 1.0
        return Prediction(targets, full, sigma, np.zeros(full.shape[:-1], np.float32), prob)


def rollout(world: World, scene: Scene, plans: np.ndarray, times: np.ndarray, targets: np.ndarray) -> np.ndarray:
    """The true positions (K, N, 25, 2) of the Scene's agents ``targets`` (N,), relative to its origin, while
    the ego follows each plan (K, P, 2; relative to the origin, at ``times`` (P,) s) in a copy of ``world``
    (the K copies stepped together, ``step_frames``: each ends as it would alone).

    A vehicle that leaves the simulated window continues its last frame's motion (constant velocity from
    the start if it was never seen).
    """
    still = np.zeros((1, PLAN_WAYPOINTS, 2))  # constant velocity ignores the plan
    base = ConstantVelocity().predict(scene, still, targets).mean[0, :, 0].astype(np.float64)
    mean = np.repeat(base[None], len(plans), axis=0)  # (K, N, F, 2)
    wanted = scene.ids[targets]
    branches = [world.clone(history=False) for _ in plans]
    for branch, plan in zip(branches, plans):
        branch.ego.follow(Plan(plan + scene.origin, times))
    for f in range(FUTURE_FRAMES):
        step_frames(branches)  # all candidates' worlds advance together, their traffic batched
        for k, branch in enumerate(branches):
            ids, states, _ = branch.vehicle_states()
            order = np.argsort(ids)
            at = np.clip(np.searchsorted(ids, wanted, sorter=order), 0, len(ids) - 1)
            rows = order[at]
            present = ids[rows] == wanted
            mean[k, present, f] = states[rows[present], :2] - scene.origin
            if f and (~present).any():  # gone: continue from the last frame's motion
                step = mean[k, ~present, f - 1] - (mean[k, ~present, f - 2] if f > 1 else scene.current[
                    targets[~present], :2])
                mean[k, ~present, f] = mean[k, ~present, f - 1] + step
    return mean
class MarginalOracle(Predictor):
    """Every vehicle's true future under one fixed ego plan (lane keep at the current speed), for every candidate.

    It reuses ``OracleResponses``' rollout for that single plan; the answer ignores the candidates.
    """

    name = "oracle_marginal"
    conditional = False
    area = None
    num_modes = 1

    def __init__(self, episode, sigma_m: float = ORACLE_SIGMA_M):
        self.responses = OracleResponses(episode, sigma_m)

    def predict(self, scene: Scene, plans: np.ndarray, targets: np.ndarray | None = None, *,
                min_mode_prob: float = 0.0) -> Prediction:
        """The lane-keep future, repeated for each of the rough plans (K, 5, 2)."""
        return self._for_each(self._lane_keep(scene, targets), len(check_inputs(scene, plans, min_mode_prob)))

    def predict_trajectories(self, scene: Scene, trajectories: np.ndarray, targets: np.ndarray | None = None, *,
                             min_mode_prob: float = 0.0) -> Prediction:
        """The lane-keep future, repeated for each of the dense trajectories (K, 25, 2)."""
        check_min_mode_prob(min_mode_prob)
        return self._for_each(self._lane_keep(scene, targets), len(trajectories))

    def _lane_keep(self, scene: Scene, targets: np.ndarray | None) -> Prediction:
        keep = self.responses.episode.world.lane_keep_plan()
        return self.responses.predict(scene, (keep.waypoints - scene.origin)[None], targets)

    @staticmethod
    def _for_each(one: Prediction, k: int) -> Prediction:
        def repeat(a: np.ndarray) -> np.ndarray:
            return np.repeat(a, k, axis=0)

        return Prediction(one.targets, repeat(one.mean), repeat(one.sigma), repeat(one.rho), repeat(one.mode_prob))

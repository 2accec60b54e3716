"""Open-loop metrics of a predictor on a dataset file (the paper's protocol plus counterfactual tests).

- RMSE (m) at 1..5 s of the most probable maneuver's mean;
- NLL (nats) at 1..5 s of the truth under the full mixture (log-sum-exp over the 6 modes);
- minADE / minFDE (m) over the 6 modes' means, and maneuver accuracy (most probable mode = true mode);
- the lateral head: the confusion matrix of the true lateral maneuver (rows: keep, left, right) against
  the argmax of the lateral marginal (the mode probabilities summed over the longitudinal classes),
  ``lane_change_recall`` (the share of true left/right targets whose argmax is the true class),
  ``lateral_ce`` (cross-entropy of the true class under the marginal, nats; null for a model that
  gives a true class probability 0, as constant velocity does) and ``lateral_ce_prior`` (the same
  for the training set's class frequencies, when they are given);
- on counterfactual samples (``branch >= 0``; branches where someone crashed are left out): the reaction
  error (ADE/FDE of the most probable mean on these branches, the ego plans that were not taken), and
  the sensitivity error: for each target seen in two branches of one branching state, the mean
  distance over frames between the predicted difference of its two responses and the true difference
  (``cf_true_difference_m`` is the size of the true difference, the error of a predictor that ignores
  the plan is about that). The ``_reactive`` figures keep the pairs whose true responses differ by
  more than ``REACTIVE_M`` at 5 s (most targets do not react to the ego at all).

``per_episode`` holds each episode's sums (squared errors and NLLs per horizon, target counts), so
that two evaluations of one file can be compared by a paired bootstrap over episodes
(``paired_bootstrap``) without running the models again.

Each sample's own ego future is the plan (``rough=True``: a planner's kind of coarse candidate for
it, ``citsim.training.data.coarse_plan``). Samples where someone crashed are not evaluated here (see
``training.data.load_samples``); the eval command reports them separately on request.
"""

from __future__ import annotations

import itertools
import sys

import numpy as np
import torch
from tqdm import tqdm

from citsim.models.batch import ModelInput
from citsim.models.gaussian import mixture_nll
from citsim.models.network import ConditionalNet
from citsim.predictors.base import Predictor, check_prediction, mode_index
from citsim.training.data import Truth, make_batch, sample_scene
from envs.dataset import LATERAL_MANEUVERS, LONGITUDINAL_MANEUVERS
from envs.plan import PLAN_TIMES, ROUGH_FRAME_INDEX

HORIZONS_S = PLAN_TIMES.tolist()
REACTIVE_M = 1.0  # pairs whose true responses differ by more than this at 5 s count as "reactive"
BOOTSTRAP_RESAMPLES = 10000
BOOTSTRAP_SEED = 0  # every comparison of n episodes uses the same resamples: tables are reproducible


def predictor_outputs(predictor: Predictor, arrays: dict[str, np.ndarray], idx: np.ndarray,
                      inp: ModelInput) -> dict[str, torch.Tensor]:
    """Any ``Predictor``'s answers for a batch's targets, in the networks' layout (1, T, ...).

    Each sample becomes the Scene a planner would have seen and its plan the dense ego future.
    """
    scenes, agents = inp.target_scene.numpy(), inp.target_agent.numpy()
    parts = []
    for s in np.unique(scenes):  # ascending, as the batch orders its targets
        i = idx[s]
        slots = np.flatnonzero(arrays["agent_mask"][i])  # slot -> row of the sample's Scene
        targets = np.searchsorted(slots, agents[scenes == s])
        plan = inp.plans[s].numpy().astype(np.float64)
        prediction = predictor.predict_trajectories(sample_scene(arrays, i), plan, targets)
        check_prediction(prediction, len(plan), targets)
        parts.append(prediction)
    with np.errstate(divide="ignore"):
        logp = [np.log(p.mode_prob) for p in parts]
    return {name: torch.from_numpy(np.concatenate(values, axis=1).astype(np.float32)) for name, values in
            {"mean": [p.mean for p in parts], "sigma": [p.sigma for p in parts], "rho": [p.rho for p in parts],
             "mode_logp": logp}.items()}


def outputs(model: ConditionalNet | Predictor, arrays: dict[str, np.ndarray], idx: np.ndarray,
            inp: ModelInput) -> dict[str, torch.Tensor]:
    if isinstance(model, Predictor):
        return predictor_outputs(model, arrays, idx, inp)
    with torch.inference_mode():
        return model(inp)


class MetricSums:
    """Running sums over batches; ``result()`` turns them into the report."""

    def __init__(self, lateral_prior: np.ndarray | None = None):
        self.lateral_prior = lateral_prior
        self.confusion = np.zeros((len(LATERAL_MANEUVERS),) * 2, np.int64)
        self.lateral_ce = self.lateral_ce_prior = 0.0
        self.per_target: list[tuple[np.ndarray, ...]] = []  # (episode keys (T, 2), squared errors, NLLs (T, H))
        self.targets = 0
        self.samples = 0
        self.min_ade = self.min_fde = self.correct = 0.0
        self.cf_rows: list[tuple] = []  # ((source, group), branch, agent id, predicted (25, 2), true (25, 2))

    def update(self, out: dict[str, torch.Tensor], truth: Truth, meta: dict[str, np.ndarray]) -> None:
        mean, logp = out["mean"][0], out["mode_logp"][0]
        best = logp.argmax(-1)
        rows = torch.arange(len(best))
        best_mean = mean[rows, best]
        err = torch.linalg.vector_norm(best_mean - truth.future, dim=-1)
        nll = mixture_nll(mean, out["sigma"][0], out["rho"][0], logp, truth.future)
        self.per_target.append((np.stack([meta["source"], meta["episode_seed"]], -1),
                                (err[:, ROUGH_FRAME_INDEX] ** 2).numpy().astype(np.float64),
                                nll[:, ROUGH_FRAME_INDEX].numpy().astype(np.float64)))
        mode_err = torch.linalg.vector_norm(mean - truth.future[:, None], dim=-1)  # (T, 6, 25)
        self.min_ade += mode_err.mean(-1).min(-1).values.sum().item()
        self.min_fde += mode_err[..., -1].min(-1).values.sum().item()
        true_mode = torch.as_tensor(mode_index(truth.lateral.numpy(), truth.longitudinal.numpy()))
        self.correct += (best == true_mode).sum().item()
        self._lateral(logp, truth.lateral.numpy())
        self.targets += len(best)
        cf = meta["branch"] >= 0
        for i in np.nonzero(cf)[0]:
            self.cf_rows.append(((int(meta["source"][i]), int(meta["group"][i])), int(meta["branch"][i]),
                                 int(meta["agent_id"][i]),
                                 best_mean[i].numpy(), truth.future[i].numpy()))

    def _lateral(self, mode_logp: torch.Tensor, lateral: np.ndarray) -> None:
        lat_logp = torch.logsumexp(mode_logp.view(-1, len(LATERAL_MANEUVERS), len(LONGITUDINAL_MANEUVERS)), -1)
        np.add.at(self.confusion, (lateral, lat_logp.argmax(-1).numpy()), 1)
        self.lateral_ce -= lat_logp[torch.arange(len(lateral)), torch.from_numpy(lateral)].sum().item()
        if self.lateral_prior is not None:
            with np.errstate(divide="ignore"):
                self.lateral_ce_prior -= np.log(self.lateral_prior[lateral]).sum()

    def lateral(self) -> dict:
        changes = self.confusion[1:].sum()
        n = max(self.targets, 1)
        out = {"lateral_confusion": self.confusion.tolist(),
               "lane_change_recall": float(np.trace(self.confusion[1:, 1:]) / changes) if changes else None,
               "lateral_ce": self.lateral_ce / n if np.isfinite(self.lateral_ce) else None}
        if self.lateral_prior is not None:
            out["lateral_ce_prior"] = self.lateral_ce_prior / n if np.isfinite(self.lateral_ce_prior) else None
        return out

    def counterfactual(self) -> dict:
        if not self.cf_rows:
            return {}
        pred = np.stack([r[3] for r in self.cf_rows])
        true = np.stack([r[4] for r in self.cf_rows])
        err = np.linalg.norm(pred - true, axis=-1)
        out = {"cf_targets": len(self.cf_rows), "cf_reaction_ade_m": float(err.mean()),
               "cf_reaction_fde_m": float(err[:, -1].mean())}
        by_target: dict[tuple, list[int]] = {}
        for i, (group, _, agent, _, _) in enumerate(self.cf_rows):
            by_target.setdefault((group, agent), []).append(i)
        pairs = np.array([p for rows in by_target.values() for p in itertools.combinations(rows, 2)], np.int64)
        if len(pairs):
            d_pred = pred[pairs[:, 0]] - pred[pairs[:, 1]]
            d_true = true[pairs[:, 0]] - true[pairs[:, 1]]
            error = np.linalg.norm(d_pred - d_true, axis=-1).mean(-1)
            size = np.linalg.norm(d_true, axis=-1)
            reactive = size[:, -1] > REACTIVE_M
            out.update(cf_pairs=len(pairs), cf_sensitivity_error_m=float(error.mean()),
                       cf_true_difference_m=float(size.mean()), cf_reactive_pairs=int(reactive.sum()))
            if reactive.any():
                out.update(cf_sensitivity_error_reactive_m=float(error[reactive].mean()),
                           cf_true_difference_reactive_m=float(size[reactive].mean()))
        return out

    def per_episode(self) -> dict:
        """Per episode (source file index, episode seed): its targets and their summed squared errors and NLLs."""
        keys, sq, nll = (np.concatenate(parts) for parts in zip(*self.per_target))
        episodes, which = np.unique(keys, axis=0, return_inverse=True)
        which = which.ravel()
        sums = np.zeros((2, len(episodes), len(HORIZONS_S)))
        np.add.at(sums[0], which, sq)
        np.add.at(sums[1], which, nll)
        return {"source": episodes[:, 0].tolist(), "episode_seed": episodes[:, 1].tolist(),
                "targets": np.bincount(which, minlength=len(episodes)).tolist(),
                "sq_error_m2": sums[0].tolist(), "nll_sum": sums[1].tolist()}

    def result(self) -> dict:
        n = max(self.targets, 1)
        episodes = self.per_episode()
        figures = pooled_figures(*(np.asarray(episodes[k]).sum(0) for k in ("sq_error_m2", "nll_sum", "targets")))
        return {
            "n_samples": self.samples,
            "n_targets": self.targets,
            "horizons_s": HORIZONS_S,
            "rmse_m": figures["rmse_m"].tolist(),
            "nll": figures["nll"].tolist(),
            "min_ade_m": self.min_ade / n,
            "min_fde_m": self.min_fde / n,
            "maneuver_accuracy": self.correct / n,
            **self.lateral(),
            **self.counterfactual(),
            "per_episode": episodes,
        }


def pooled_figures(sq: np.ndarray, nll: np.ndarray, targets: np.ndarray) -> dict[str, np.ndarray]:
    """RMSE and NLL per horizon and on average over the horizons from sums over targets.

    ``sq``, ``nll``: summed squared errors and NLLs (..., H); ``targets``: their counts (...). RMSE
    is the root of the pooled mean square, not a mean of per-episode RMSEs.
    """
    n = np.asarray(targets, np.float64)[..., None]
    rmse, nll = np.sqrt(sq / n), nll / n
    return {"rmse_m": rmse, "rmse_avg_m": rmse.mean(-1), "nll": nll, "nll_avg": nll.mean(-1)}


def _episode_sums(result: dict) -> tuple[list[tuple[int, int]], np.ndarray, np.ndarray, np.ndarray]:
    e = result["per_episode"]
    return (list(zip(e["source"], e["episode_seed"])), np.asarray(e["sq_error_m2"], np.float64),
            np.asarray(e["nll_sum"], np.float64), np.asarray(e["targets"], np.int64))


def episode_resamples(episodes: int) -> np.ndarray:
    """(BOOTSTRAP_RESAMPLES, episodes) how often each episode is drawn, with replacement, in each resample."""
    draws = np.random.default_rng(BOOTSTRAP_SEED).integers(0, episodes, size=(BOOTSTRAP_RESAMPLES, episodes))
    flat = (np.arange(BOOTSTRAP_RESAMPLES)[:, None] * episodes + draws).ravel()
    return np.bincount(flat, minlength=BOOTSTRAP_RESAMPLES * episodes).reshape(BOOTSTRAP_RESAMPLES, episodes)


def paired_bootstrap(a: dict, b: dict) -> dict:
    """``a`` minus ``b`` (two ``evaluate`` results on the same targets) in each figure of ``pooled_figures``.

    Each figure: ``{"diff": a - b on all episodes, "ci95": [low, high]}``, the percentile bootstrap
    95 % interval over episodes: episodes are drawn with replacement, the same draw for both models,
    and each resample's figures are recomputed from its summed errors. ``ci95`` is null with fewer
    than 2 episodes.
    """
    keys_a, *sums_a = _episode_sums(a)
    keys_b, *sums_b = _episode_sums(b)
    if keys_a != keys_b or not np.array_equal(sums_a[2], sums_b[2]):
        raise ValueError("the two evaluations are not on the same episodes and targets; evaluate both models "
                         "on the same data file(s)")
    whole_a, whole_b = (pooled_figures(*(s.sum(0) for s in sums)) for sums in (sums_a, sums_b))
    out = {k: {"diff": (whole_a[k] - whole_b[k]).tolist(), "ci95": None} for k in whole_a}
    if len(keys_a) < 2:
        return out
    counts = episode_resamples(len(keys_a))
    fa, fb = (pooled_figures(counts @ sq, counts @ nll, counts @ n) for sq, nll, n in (sums_a, sums_b))
    for k in out:
        low, high = np.percentile(fa[k] - fb[k], [2.5, 97.5], axis=0)
        out[k]["ci95"] = [low.tolist(), high.tolist()]
    return out


def is_tie(difference: dict, index: int | None = None) -> bool | None:
    """Whether a ``paired_bootstrap`` figure's interval contains 0 (``index``: the horizon of a per-horizon one)."""
    if difference["ci95"] is None:
        return None
    low, high = (v if index is None else v[index] for v in difference["ci95"])
    return bool(low <= 0 <= high)


def difference_cell(difference: dict, index: int | None = None) -> str:
    """"diff [low, high]", with "tie" where the interval contains 0; "diff (no CI)" for a single episode."""
    def at(values):
        return values if index is None else values[index]

    diff = f"{at(difference['diff']):+.2f}"
    if difference["ci95"] is None:
        return f"{diff} (no CI)"
    low, high = (at(v) for v in difference["ci95"])
    return f"{diff} [{low:+.2f}, {high:+.2f}]" + (" tie" if is_tie(difference, index) else "")


def difference_table(differences: dict) -> str:
    """A ``paired_bootstrap`` result as a two-column table: every figure, per horizon and on average."""
    lines = ["| figure | difference [95 % CI] |", "|---|---|"]
    for name, per_horizon, average in (("RMSE", "rmse_m", "rmse_avg_m"), ("NLL", "nll", "nll_avg")):
        lines += [f"| {name} {h:g} s | {difference_cell(differences[per_horizon], i)} |"
                  for i, h in enumerate(HORIZONS_S)]
        lines.append(f"| {name} avg | {difference_cell(differences[average])} |")
    return "\n".join(lines)


def evaluate(model: ConditionalNet | Predictor, arrays: dict[str, np.ndarray], rough: bool,
             batch_size: int = 64, progress: bool = False, lateral_prior: np.ndarray | None = None) -> dict:
    """Metrics of ``model`` (a network, or any ``Predictor``) on sample arrays (``training.data.load_samples``).

    ``lateral_prior``: the training set's lateral class frequencies (3,), for ``lateral_ce_prior``.
    """
    sums = MetricSums(lateral_prior)
    n = len(arrays["origin"])
    starts = range(0, n, batch_size)
    for start in tqdm(starts, desc="eval", unit="batch", file=sys.stderr, disable=not progress):
        idx = np.arange(start, min(start + batch_size, n))
        inp, truth = make_batch(arrays, idx, rough)
        if len(inp.target_scene) == 0:
            continue
        sample = idx[inp.target_scene.numpy()]
        meta = {"branch": arrays["branch"][sample],
                "group": arrays["group"][sample], "source": arrays.get("source", np.zeros(n, np.int64))[sample],
                "agent_id": arrays["agent_id"][sample, inp.target_agent.numpy()],
                "episode_seed": arrays["episode_seed"][sample]}
        sums.update(outputs(model, arrays, idx, inp), truth, meta)
        sums.samples += len(idx)
    if sums.targets == 0:
        raise ValueError("no target with a complete future to evaluate")
    return sums.result()


def markdown_table(results: list[dict]) -> str:
    """The paper-style table: RMSE / NLL per horizon, then the summary and counterfactual figures."""
    head = "| model | plan | " + " | ".join(f"{h:g} s RMSE/NLL" for h in HORIZONS_S) + " |"
    lines = [head, "|" + "---|" * (2 + len(HORIZONS_S))]
    for r in results:
        cells = " | ".join(f"{a:.2f}/{b:.2f}" for a, b in zip(r["rmse_m"], r["nll"]))
        lines.append(f"| {r['model']} | {r.get('plan', '')} | {cells} |")
    lines += ["", "| model | plan | minADE (m) | minFDE (m) | maneuver acc. | CF reaction ADE (m) "
              "| CF sensitivity err. (m) | CF true diff. (m) | CF sens. err., reactive (m) | CF true diff., reactive (m) |",
              "|" + "---|" * 10]
    fmt = lambda r, k, f="{:.2f}": f.format(r[k]) if k in r else "-"  # noqa: E731
    for r in results:
        lines.append(f"| {r['model']} | {r.get('plan', '')} | {fmt(r, 'min_ade_m')} | {fmt(r, 'min_fde_m')} "
                     f"| {fmt(r, 'maneuver_accuracy', '{:.1%}')} | {fmt(r, 'cf_reaction_ade_m')} "
                     f"| {fmt(r, 'cf_sensitivity_error_m')} | {fmt(r, 'cf_true_difference_m')} "
                     f"| {fmt(r, 'cf_sensitivity_error_reactive_m')} | {fmt(r, 'cf_true_difference_reactive_m')} |")
    return "\n".join(lines)

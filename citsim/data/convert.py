"""Convert recorded driving data into ``.citsim`` files, split by vehicle as CS-LSTM and PiP split it.

One recording is read, windowed and streamed into the output files at a
time. The split is by ego vehicle, per recording: by default its vehicle
ids in ascending order (NGSIM and highD number vehicles by their time of
entry) are cut at 70 % and 80 %, as PiP's preprocessing does, so the test
vehicles drive after the training ones; with a seed the ids are shuffled
first. Split by samples, the cuts fall where the vehicles' sample counts
reach those shares (each vehicle still whole in one split; the recording is
windowed twice). Outputs are ``OUT_train.citsim``, ``OUT_val.citsim`` and
``OUT_test.citsim`` (or ``OUT.citsim`` without a split); each is written to a
``.tmp`` file and renamed only when the whole conversion succeeded.
"""

from __future__ import annotations

import dataclasses
import sys
from contextlib import ExitStack
from pathlib import Path
from typing import Callable, Iterator, Sequence

import numpy as np
from tqdm import tqdm

from citsim.data import commonroad, highd, interaction, mat, ngsim
from citsim.data.tracks import ConvertError, Tracks
from citsim.data.windows import AREA, CONTEXT_RANGE_M, frame_range, iter_samples
from envs.dataset import DEFAULT_MAX_AGENTS, DatasetWriter, sample_fields
from envs.labels import check_rule
from envs.lanelets import RoadFrame
from envs.scene import FRAME_HZ

FORMATS = ("ngsim", "highd", "mat", "interaction", "commonroad")
SPLIT_BY = ("vehicles", "samples")
MAP = "lanelet2 map"  # what sniff() calls an OSM map
SHARE_NOTE = 0.05  # sample shares further than this from the split fractions are pointed out
SPLIT_NAMES = ("train", "val", "test")
PAPER_SPLIT = (0.7, 0.1, 0.2)
SUFFIX = ".citsim"


def parse_split(text: str) -> tuple[float, float, float] | None:
    """``"0.7,0.1,0.2"`` -> fractions (train, val, test); ``"none"`` -> None (one output file)."""
    if text.strip().lower() == "none":
        return None
    try:
        parts = tuple(float(p) for p in text.split(","))
    except ValueError:
        parts = ()
    if len(parts) != 3 or min(parts) < 0 or abs(sum(parts) - 1.0) > 1e-6:
        raise ConvertError(f"--split {text!r}: give three non-negative fractions train,val,test summing to 1 "
                           f"(e.g. 0.7,0.1,0.2), or 'none'")
    return parts


def output_paths(out: Path, split: Sequence[float] | None) -> dict[str, Path]:
    """Output file per split name (``OUT_train.citsim``, ...), or ``{"all": OUT.citsim}``."""
    stem = out.with_name(out.name[: -len(SUFFIX)]) if out.name.endswith(SUFFIX) else out
    if split is None:
        return {"all": stem.with_name(stem.name + SUFFIX)}
    return {name: stem.with_name(f"{stem.name}_{name}{SUFFIX}") for name in SPLIT_NAMES}


def split_vehicles(vehicles: np.ndarray, fractions: Sequence[float], seed: int | None, recording: int,
                   samples: dict[int, int] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(sorted vehicle ids, split index of each): cut at the cumulative fractions of the id order.

    With ``samples`` (vehicle id -> its sample count) the cuts fall at those
    fractions of the samples instead of the vehicles.
    """
    ids = np.unique(vehicles)
    order = ids if seed is None else np.random.default_rng([seed, recording]).permutation(ids)
    if samples is None:
        cuts = np.round(np.cumsum(fractions)[:-1] * len(ids)).astype(int)
        split = np.searchsorted(cuts, np.arange(len(ids)), side="right")
    else:
        weight = np.array([samples.get(v, 0) for v in order.tolist()], np.float64)
        middle = (np.cumsum(weight) - 0.5 * weight) / max(weight.sum(), 1.0)
        split = np.searchsorted(np.cumsum(fractions)[:-1], middle, side="right")
    rank = np.empty(len(ids), np.int64)
    rank[np.searchsorted(ids, order)] = np.arange(len(ids))
    return ids, split[rank]


def sniff(path: Path) -> str | None:
    """The format whose layout the file's start has (``MAP`` for an OSM map), or None if none."""
    with open(path, "rb") as f:
        head = f.read(4096)
    if head.startswith(b"MATLAB") or mat.HDF5_SIGNATURE in (head[:8], head[512:520]):
        return "mat"
    text = head.decode("utf-8", errors="replace").lstrip("\ufeff")
    if text.lstrip().startswith("<"):
        return "commonroad" if "<commonRoad" in text else MAP if "<osm" in text else None
    first = text.splitlines()[0] if text else ""
    fields = [c.strip().strip('"').lower() for c in first.split(",")]
    if fields[:4] == ["case_id", "track_id", "frame_id", "timestamp_ms"]:
        return "interaction"
    if fields[:2] in (["frame", "id"], ["id", "width"], ["id", "framerate"]):
        return "highd"
    words = [c.lower() for c in first.split()]
    if fields[:2] == ["vehicle_id", "frame_id"] or len(fields) == len(ngsim.PORTAL_COLUMNS) or \
            words[:2] == ["vehicle_id", "frame_id"] or (len(words) == len(ngsim.COLUMNS) and "," not in first):
        return "ngsim"
    return None


def _check_layout(path: Path, fmt: str) -> None:
    found = sniff(path)
    if found == MAP:
        raise ConvertError(f"{path}: this looks like a lanelet2 map (.osm); give it with --map to --format interaction")
    if found is not None and found != fmt:
        raise ConvertError(f"{path}: this looks like a {found} file; use --format {found}")


def _reader(fmt: str, mat_unit: str, mat_hz: float, locations: Sequence[str] | None, map_path: Path | None,
            warn: Callable[[str], None]) -> Callable[[Path], Iterator[Tracks]]:
    if fmt == "ngsim":
        return lambda path: ngsim.read(path, locations, warn)
    if fmt == "highd":
        return highd.read
    if fmt == "interaction":
        frame = RoadFrame(interaction.read_map(map_path), str(map_path))
        return lambda path: interaction.read(path, frame, warn)
    if fmt == "commonroad":
        return lambda path: commonroad.read(path, warn)
    return lambda path: mat.read(path, unit=mat_unit, hz=mat_hz)


def check_options(fmt: str, locations: Sequence[str] | None, map_path: Path | None, split_by: str) -> None:
    """Refuse options the format does not take, or a missing --map."""
    if split_by not in SPLIT_BY:
        raise ConvertError(f"unknown split basis {split_by!r}; valid: {', '.join(SPLIT_BY)}")
    if locations and fmt != "ngsim":
        raise ConvertError(f"--location selects NGSIM locations; --format {fmt} does not take it")
    if fmt == "interaction" and map_path is None:
        raise ConvertError("--format interaction needs the location's lanelet2 map: --map MAP.osm")
    if map_path is not None:
        if fmt != "interaction":
            raise ConvertError(f"--map is the lanelet2 map of INTERACTION tracks; --format {fmt} does not take it")
        if not map_path.is_file():
            raise ConvertError(f"--map {map_path}: no such file")
        found = sniff(map_path)
        if found != MAP:
            raise ConvertError(f"--map {map_path}: not a lanelet2 .osm map"
                               + (f" (this looks like a {found} file)" if found else ""))


def input_files(fmt: str, inputs: Sequence[Path]) -> list[Path]:
    """The input files, checked to exist (highD folders expand to their NN_tracks.csv files)."""
    if fmt not in FORMATS:
        raise ConvertError(f"unknown format {fmt!r}; valid: {', '.join(FORMATS)}")
    if not inputs:
        raise ConvertError("no input files given")
    for path in inputs:
        if not path.exists():
            raise ConvertError(f"{path}: no such file or folder")
        if path.is_file():
            _check_layout(path, fmt)
    if fmt == "highd":
        return highd.find_recordings(list(inputs))
    for path in inputs:
        if not path.is_file():
            raise ConvertError(f"{path}: not a file (give the {fmt} files themselves)")
    return list(inputs)


class _Outputs:
    """The open output files of one conversion (one per split), fed batch by batch, with their counts."""

    def __init__(self, stack: ExitStack, paths: dict[str, Path], max_agents: int, metadata: dict):
        self.paths = paths
        self.writers = [stack.enter_context(DatasetWriter(path, sample_fields(max_agents), {**metadata, "split": name}))
                        for name, path in paths.items()]
        self.counts = {name: {"samples": 0, "targets": 0} for name in paths}
        self.groups = 0

    def write(self, batch: dict[str, np.ndarray], part: np.ndarray) -> None:
        """Number the samples' groups and send each to the file of its split index ``part``."""
        n = len(part)
        batch["group"] = np.arange(self.groups, self.groups + n)
        self.groups += n
        for k, (name, writer) in enumerate(zip(self.paths, self.writers)):
            sel = part == k
            if sel.any():
                writer.append({key: value[sel] for key, value in batch.items()})
                self.counts[name]["samples"] += int(sel.sum())
                self.counts[name]["targets"] += int(batch["is_target"][sel].sum())

    def check_filled(self, source: str, split_given: bool) -> None:
        empty = [name for name, c in self.counts.items() if c["samples"] == 0]
        if empty:
            raise ConvertError(f"{source}: no samples for the {' and '.join(empty)} split(s): no ego with 3 s of "
                               f"history and 5 s of future has a target vehicle (full history and future, within "
                               f"{AREA.ahead_m:g} m along the road and {AREA.lateral_m:g} m across)"
                               + ("; give more vehicles or --split none" if split_given else ""))


def _egos(batches: Iterator[dict[str, np.ndarray] | None], bar: tqdm) -> Iterator[dict[str, np.ndarray]]:
    for batch in batches:
        bar.update(1)
        if batch is not None:
            yield batch


def _sample_counts(tracks: Tracks, max_agents: int, index: int, stride: int, bar: tqdm) -> dict[int, int]:
    """Samples per ego vehicle of a recording (a first windowing pass, for the split by samples; labels do not
    change which samples there are)."""
    egos = [b["agent_id"][:, 0] for b in _egos(iter_samples(tracks, max_agents, index, stride), bar)]
    ids, counts = np.unique(np.concatenate(egos) if egos else np.zeros(0, np.int64), return_counts=True)
    return dict(zip(ids.tolist(), counts.tolist()))


def _convert_recording(tracks: Tracks, index: int, outputs: _Outputs, split: Sequence[float] | None,
                       split_by: str, seed: int | None, max_agents: int, stride: int, labels: str,
                       bar: tqdm) -> None:
    if split is not None:
        samples = _sample_counts(tracks, max_agents, index, stride, bar) if split_by == "samples" else None
        ids, split_index = split_vehicles(tracks.vehicle, split, seed, index, samples)
    for batch in _egos(iter_samples(tracks, max_agents, index, stride, labels), bar):
        ego = batch["agent_id"][:, 0]
        outputs.write(batch, np.zeros(len(ego), int) if split is None else split_index[np.searchsorted(ids, ego)])


def share_note(counts: dict[str, dict], split: Sequence[float]) -> str | None:
    """A note where the vehicle split's sample shares stray from its fractions (None where they do not)."""
    total = sum(c["samples"] for c in counts.values())
    shares = [counts[name]["samples"] / total for name in SPLIT_NAMES]
    if max(abs(a - b) for a, b in zip(shares, split)) <= SHARE_NOTE:
        return None
    return (f"the split is by vehicle: its sample shares {'/'.join(f'{100 * a:.0f}' for a in shares)} % differ from "
            f"the {'/'.join(f'{100 * f:.0f}' for f in split)} % of vehicles; --split-by samples balances them "
            f"(each vehicle still whole in one split)")


def convert(fmt: str, inputs: Sequence[Path], out: Path, split: Sequence[float] | None = PAPER_SPLIT,
            seed: int | None = None, max_agents: int = DEFAULT_MAX_AGENTS, stride: int = 1,
            mat_unit: str = "feet", mat_hz: float = mat.DEFAULT_HZ, progress: bool = True,
            split_by: str = "vehicles", locations: Sequence[str] | None = None, map_path: Path | None = None,
            labels: str = "cue") -> dict:
    """Convert ``inputs`` of format ``fmt`` into the split files; returns a summary (with its warnings).

    ``labels`` is the maneuver label rule (``envs.labels``; ``"cslstm"`` to compare with the paper).
    """
    check_options(fmt, locations, map_path, split_by)
    check_rule(labels)
    files = input_files(fmt, inputs)
    if max_agents < 2:
        raise ConvertError(f"max agents must be at least 2 (the ego and one target), got {max_agents}")
    if stride < 1:
        raise ConvertError(f"stride must be at least 1, got {stride}")
    warnings: list[str] = []
    read = _reader(fmt, mat_unit, mat_hz, locations, map_path, warnings.append)
    paths = output_paths(out, split)
    recordings: list[str] = []
    metadata = {"source": fmt, "inputs": [str(p) for p in files], "recordings": recordings,
                "split_fractions": None if split is None else list(split), "split_seed": seed,
                "split_by": split_by, "map": None if map_path is None else str(map_path),
                "frame_hz": FRAME_HZ, "stride": stride, "area": dataclasses.asdict(AREA), "labels": labels,
                "context_range_m": CONTEXT_RANGE_M,
                "episode_seed": "index into metadata.recordings", "frame": "5 Hz frame index in the recording"}
    passes = 2 if split is not None and split_by == "samples" else 1
    with ExitStack() as stack:
        outputs = _Outputs(stack, paths, max_agents, metadata)
        for i, path in enumerate(files):
            for tracks in read(path):
                recordings.append(tracks.name)
                with tqdm(total=passes * len(frame_range(tracks)), unit="frame", file=sys.stderr,
                          desc=f"[{i + 1}/{len(files)}] {Path(tracks.name).name}", disable=not progress,
                          leave=False) as bar:
                    _convert_recording(tracks, len(recordings) - 1, outputs, split, split_by, seed, max_agents,
                                       stride, labels, bar)
                del tracks  # free this recording before the next one is read
        source = str(files[0]) if len(files) == 1 else f"{files[0]} and {len(files) - 1} more input(s)"
        outputs.check_filled(source, split is not None)
    counts = outputs.counts
    total = sum(c["samples"] for c in counts.values())
    if split is not None and split_by == "vehicles":
        note = share_note(counts, split)
        warnings += [note] if note else []
    return {"format": fmt, "recordings": list(recordings), "samples": total, "warnings": warnings,
            "outputs": {name: {"path": str(paths[name]), **counts[name], "share": counts[name]["samples"] / total}
                        for name in paths}}

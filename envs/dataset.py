"""The citsim dataset file: fixed-shape sample arrays in checksummed chunks.

Layout of a ``.citsim`` file (all integers little-endian)::

    b"CITSIMDS" | u32 format version
    chunk 0 | chunk 1 | ...          raw C-order arrays, field after field
    footer                           UTF-8 JSON: fields (in chunk order), chunks, metadata
    u64 footer length | 32 bytes SHA-256 of the footer | b"CITSIMEND"

Each chunk holds ``n`` samples of every field, back to back; the footer
records each chunk's offset, sample count and SHA-256, and has its own
checksum (format 2; format 1 files, without it, are still read). Files are
written under a temporary name of the writing process and renamed when
complete, so a crash never leaves a file that looks whole, and a second
writer of the same path is refused (a lock). A truncated file has no end
marker, a corrupt footer or chunk fails its checksum, a footer whose
chunks do not tile the data section is refused: all with the file named.

``read_samples`` reads a file of prediction samples and checks it against
``sample_fields`` (every field's name, dtype and shape) and its values
(finite numbers, maneuver labels in range), naming the field and sample.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import struct
from contextlib import ExitStack
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

import numpy as np

from envs import fileio
from envs.plan import ROUGH_FRAME_INDEX
from envs.scene import FUTURE_FRAMES, HISTORY_FRAMES, STATE_FIELDS

MAGIC = b"CITSIMDS"
END_MAGIC = b"CITSIMEND"
FORMAT_VERSION = 4  # 4: "clean_future", "ego_plan"; 3: per-vehicle "crashed"; 2: a footer checksum, the metric area,
READABLE_VERSIONS = (1, 2, 3, 4)  # "cue" labels (envs.labels); 1: no footer checksum, lane-numbered area, CS-LSTM labels
HEX64 = re.compile(r"[0-9a-f]{64}")
DEFAULT_MAX_AGENTS = 32
DEFAULT_CHUNK_SAMPLES = 512

LATERAL_MANEUVERS = ("keep", "left", "right")
LONGITUDINAL_MANEUVERS = ("normal", "brake")


class DatasetError(ValueError):
    """A dataset file is missing, truncated, corrupt or of another format."""


@dataclass(frozen=True)
class Field:
    dtype: str
    shape: tuple[int, ...]  # per sample

    @property
    def sample_bytes(self) -> int:
        return int(np.dtype(self.dtype).itemsize * np.prod(self.shape, dtype=np.int64))


def sample_fields(max_agents: int = DEFAULT_MAX_AGENTS) -> dict[str, Field]:
    """The schema of one sample: a Scene (agent 0 = ego) plus everyone's true future."""
    a, h, f = max_agents, HISTORY_FRAMES, FUTURE_FRAMES
    return {
        "origin": Field("float64", (2,)),  # ego world xy at the current frame
        "agent_id": Field("int64", (a,)),
        "agent_mask": Field("bool", (a,)),  # slot holds a vehicle
        "is_target": Field("bool", (a,)),  # predict this one (full history and future, in the ego area)
        "history": Field("float32", (a, h, len(STATE_FIELDS))),  # relative to origin
        "history_mask": Field("bool", (a, h)),
        "lane": Field("int8", (a, h)),
        "size": Field("float32", (a, 2)),  # length, width in m
        "future": Field("float32", (a, f, 2)),  # xy relative to origin, 0.2 s .. 5 s
        "future_mask": Field("bool", (a, f)),
        "lateral_maneuver": Field("int8", (a,)),  # index into LATERAL_MANEUVERS
        "longitudinal_maneuver": Field("int8", (a,)),  # index into LONGITUDINAL_MANEUVERS
        "episode_seed": Field("int64", ()),
        "frame": Field("int32", ()),  # 5 Hz frame index of the current frame in its episode
        "branch": Field("int16", ()),  # -1 factual, else counterfactual branch number
        "group": Field("int64", ()),  # samples sharing one history share a group id
        "branch_crashed": Field("bool", ()),  # someone crashed within this sample's future
        "crashed": Field("bool", (a,)),  # this vehicle crashed by the end of this sample's future
        "clean_future": Field("int8", (a,)),  # future frames before its first crash (f if none; 0: crashed already)
        "ego_plan": Field("float32", (len(ROUGH_FRAME_INDEX), 2)),  # the 1 Hz plan the ego tracked, rel. to origin
    }


class DatasetWriter:
    """Streams samples into a ``.citsim`` file; use as a context manager."""

    def __init__(self, path: str | os.PathLike, fields: dict[str, Field], metadata: dict | None = None,
                 chunk_samples: int = DEFAULT_CHUNK_SAMPLES):
        self.path = Path(path)
        self.fields = fields
        self.metadata = metadata or {}
        self.chunk_samples = chunk_samples
        self._tmp = fileio.temporary_name(self.path)
        self._pending: dict[str, list[np.ndarray]] = {name: [] for name in fields}
        self._pending_count = 0
        self._chunks: list[dict] = []
        self._file = None
        self._stack: ExitStack | None = None  # holds the output lock

    def __enter__(self) -> DatasetWriter:
        if self.path.is_dir():
            raise IsADirectoryError(21, "is a folder; give the dataset's file path", str(self.path))
        fileio.ensure_folder(self.path.parent)
        with ExitStack() as stack:
            stack.enter_context(fileio.output_lock(self.path, "collect or convert"))
            with fileio.naming(self.path):
                self._file = open(self._tmp, "wb")
                self._file.write(MAGIC + struct.pack("<I", FORMAT_VERSION))
            self._stack = stack.pop_all()
        return self

    def append(self, batch: dict[str, np.ndarray]) -> None:
        """Add ``n`` samples: every field as an array of shape (n, *field.shape)."""
        missing = set(self.fields) - set(batch)
        extra = set(batch) - set(self.fields)
        if missing or extra:
            raise DatasetError(f"{self.path}: batch fields differ from the schema "
                               f"(missing {sorted(missing)}, unexpected {sorted(extra)})")
        counts = set()
        for name, field in self.fields.items():
            array = np.asarray(batch[name])
            if array.shape[1:] != field.shape:
                raise DatasetError(f"{self.path}: field {name!r} has sample shape {array.shape[1:]}, "
                                   f"expected {field.shape}")
            counts.add(array.shape[0])
            self._pending[name].append(np.ascontiguousarray(array, dtype=field.dtype))
        if len(counts) != 1:
            raise DatasetError(f"{self.path}: fields of one batch have different sample counts {sorted(counts)}")
        self._pending_count += counts.pop()
        while self._pending_count >= self.chunk_samples:
            self._flush(self.chunk_samples)

    def _flush(self, n: int) -> None:
        with fileio.naming(self.path):
            self._write_chunk(n)

    def _write_chunk(self, n: int) -> None:
        digest = hashlib.sha256()
        offset = self._file.tell()
        for name in self.fields:
            joined = np.concatenate(self._pending[name]) if len(self._pending[name]) > 1 else self._pending[name][0]
            data = joined[:n].astype(joined.dtype.newbyteorder("<"), copy=False).tobytes()
            self._file.write(data)
            digest.update(data)
            self._pending[name] = [joined[n:].copy()]  # a copy, so the flushed part can be freed
        self._pending_count -= n
        self._chunks.append({"offset": offset, "n_samples": n, "sha256": digest.hexdigest()})

    def __exit__(self, exc_type, exc, tb) -> None:
        with self._stack:
            try:
                if exc_type is None:
                    self._finish()
            except BaseException:
                self._file.close()
                self._tmp.unlink(missing_ok=True)
                raise
            self._file.close()
            if exc_type is None:
                fileio.replace(self._tmp, self.path)
            else:
                self._tmp.unlink(missing_ok=True)

    def _finish(self) -> None:
        with fileio.naming(self.path):
            if self._pending_count:
                self._write_chunk(self._pending_count)
            footer = json.dumps({
                "format_version": FORMAT_VERSION,
                "fields": [{"name": k, "dtype": f.dtype, "shape": list(f.shape)} for k, f in self.fields.items()],
                "chunks": self._chunks,
                "n_samples": sum(c["n_samples"] for c in self._chunks),
                "metadata": self.metadata,
            }, sort_keys=True).encode()
            self._file.write(footer + struct.pack("<Q", len(footer)) + hashlib.sha256(footer).digest() + END_MAGIC)
            self._file.flush()
            os.fsync(self._file.fileno())


class DatasetReader:
    """Opens a ``.citsim`` file, checks its structure, and reads chunks on demand."""

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        if not self.path.is_file():
            raise DatasetError(f"{self.path}: no such dataset file")
        with open(self.path, "rb") as f:
            self.version, footer, end_of_data = self._read_footer(f, self.path.stat().st_size)
        try:
            footer = json.loads(footer)
        except (UnicodeDecodeError, json.JSONDecodeError) as err:
            raise DatasetError(f"{self.path}: corrupt footer ({err})") from None
        self._parse_footer(footer, len(MAGIC) + 4, end_of_data)

    def _read_footer(self, f, size: int) -> tuple[int, bytes, int]:
        """(format version, footer bytes, offset where the data section ends)."""
        head = f.read(len(MAGIC) + 4)
        if len(head) < len(MAGIC) + 4 or head[:len(MAGIC)] != MAGIC:
            raise DatasetError(f"{self.path}: not a citsim dataset (bad magic)")
        (version,) = struct.unpack("<I", head[len(MAGIC):])
        if version not in READABLE_VERSIONS:
            raise DatasetError(f"{self.path}: format version {version}; this citsim reads versions "
                               f"{', '.join(map(str, READABLE_VERSIONS))} (a newer citsim wrote it?)")
        digest_len = 32 if version >= 2 else 0
        tail = 8 + digest_len + len(END_MAGIC)
        if size < len(head) + tail:
            raise DatasetError(f"{self.path}: truncated (no footer)")
        f.seek(size - tail)
        end = f.read(tail)
        if end[-len(END_MAGIC):] != END_MAGIC:
            raise DatasetError(f"{self.path}: truncated or unfinished (end marker missing)")
        (footer_len,) = struct.unpack("<Q", end[:8])
        if footer_len > size - tail - len(head):
            raise DatasetError(f"{self.path}: corrupt footer length")
        f.seek(size - tail - footer_len)
        footer = f.read(footer_len)
        if digest_len and hashlib.sha256(footer).digest() != end[8:8 + digest_len]:
            raise DatasetError(f"{self.path}: the footer fails its checksum (file corrupt)")
        return version, footer, size - tail - footer_len

    def _parse_footer(self, footer, start: int, end_of_data: int) -> None:
        """Fields, chunks and sample count from the footer; chunks must tile the data section exactly."""
        def bad(why: str) -> DatasetError:
            return DatasetError(f"{self.path}: corrupt footer ({why})")

        if not isinstance(footer, dict):
            raise bad("not a JSON object")
        try:
            self.fields = {f["name"]: Field(np.dtype(f["dtype"]).name, tuple(int(d) for d in f["shape"]))
                           for f in footer["fields"]}  # file order
        except (KeyError, TypeError, ValueError) as err:
            raise bad(f"malformed fields: {err!r}") from None
        for name, f in self.fields.items():
            if np.dtype(f.dtype).kind not in "biuf" or min(f.shape, default=0) < 0:
                raise bad(f"field {name!r} has dtype {f.dtype} and shape {f.shape}")
        self.metadata = footer.get("metadata", {})
        self.chunks, self.n_samples = footer.get("chunks"), footer.get("n_samples")
        if not isinstance(self.metadata, dict) or not isinstance(self.chunks, list):
            raise bad("metadata must be an object and chunks a list")
        stride, offset = sum(f.sample_bytes for f in self.fields.values()), start
        for i, chunk in enumerate(self.chunks):
            if not (isinstance(chunk, dict) and _count(chunk.get("offset")) and _count(chunk.get("n_samples"))
                    and isinstance(chunk.get("sha256"), str) and HEX64.fullmatch(chunk["sha256"])):
                raise bad(f"chunk {i} needs an integer offset and n_samples and a sha256")
            if chunk["offset"] != offset:
                raise bad(f"chunk {i} starts at byte {chunk['offset']}, the data before it ends at {offset}")
            offset += chunk["n_samples"] * stride
        if offset != end_of_data:
            raise bad(f"the chunks cover {offset - start} bytes of a {end_of_data - start}-byte data section")
        if self.n_samples != sum(c["n_samples"] for c in self.chunks):
            raise bad(f"n_samples {self.n_samples!r} is not the chunks' sum")

    def __len__(self) -> int:
        return self.n_samples

    def read_chunk(self, index: int) -> dict[str, np.ndarray]:
        """All fields of chunk ``index``, checksum verified."""
        chunk = self.chunks[index]
        n = chunk["n_samples"]
        with open(self.path, "rb") as f:
            f.seek(chunk["offset"])
            raw = f.read(n * sum(fl.sample_bytes for fl in self.fields.values()))
        if hashlib.sha256(raw).hexdigest() != chunk["sha256"]:
            raise DatasetError(f"{self.path}: chunk {index} fails its checksum (file corrupt)")
        out, pos = {}, 0
        for name, field in self.fields.items():
            nbytes = n * field.sample_bytes
            out[name] = np.frombuffer(raw, dtype=np.dtype(field.dtype).newbyteorder("<"), count=n * int(
                np.prod(field.shape, dtype=np.int64)), offset=pos).reshape((n, *field.shape))
            pos += nbytes
        return out

    def iter_chunks(self) -> Iterator[dict[str, np.ndarray]]:
        for i in range(len(self.chunks)):
            yield self.read_chunk(i)

    def read_all(self) -> dict[str, np.ndarray]:
        """The whole file in memory (for sets that fit)."""
        parts = list(self.iter_chunks())
        if not parts:
            return {name: np.zeros((0, *f.shape), f.dtype) for name, f in self.fields.items()}
        return {name: np.concatenate([p[name] for p in parts]) for name in self.fields}


def _count(value) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and value >= 0


# label fields and their valid values (non-target slots hold 0)
LABEL_RANGES = {"lateral_maneuver": len(LATERAL_MANEUVERS), "longitudinal_maneuver": len(LONGITUDINAL_MANEUVERS)}


def check_sample_schema(reader: DatasetReader) -> int:
    """The file's agent slots, after checking every field against ``sample_fields`` (name, dtype, shape)."""
    agents = reader.fields.get("agent_id", Field("int64", (0,))).shape[:1] or (0,)
    if reader.version < FORMAT_VERSION and "agent_id" in reader.fields:
        raise DatasetError(f"{reader.path}: prediction samples of format version {reader.version}, which has no "
                           f"per-vehicle crash frames and the ego's plan; this citsim needs version {FORMAT_VERSION}: "
                           "re-collect it")
    expected = sample_fields(agents[0])
    missing = [n for n in expected if n not in reader.fields]
    extra = [n for n in reader.fields if n not in expected]
    if missing or extra:
        raise DatasetError(f"{reader.path}: not a file of prediction samples: fields missing {missing}, "
                           f"unexpected {extra}")
    for name, field in expected.items():
        found = reader.fields[name]
        if found != field:
            raise DatasetError(f"{reader.path}: field {name!r} is {found.dtype} {found.shape} per sample, format "
                               f"version {reader.version} has {field.dtype} {field.shape}")
    return agents[0]


def check_sample_values(path: Path, arrays: dict[str, np.ndarray]) -> None:
    """Refuse NaN or infinite numbers and out-of-range labels, naming the field and the (0-based) sample."""
    for name, values in arrays.items():
        if values.dtype.kind == "f":
            bad = ~np.isfinite(values).reshape(len(values), -1).all(1)
            what = "NaN or infinite values"
        elif name in LABEL_RANGES:
            bad = ((values < 0) | (values >= LABEL_RANGES[name])).any(1)
            what = f"labels outside 0..{LABEL_RANGES[name] - 1}"
        else:
            continue
        if bad.any():
            index = np.flatnonzero(bad)
            raise DatasetError(f"{path}: field {name!r} has {what} in {len(index)} sample(s), the first is sample "
                               f"{int(index[0])}; fix or re-create the file")


def read_samples(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """Every sample of a prediction-sample file, schema and values checked."""
    reader = DatasetReader(path)
    check_sample_schema(reader)
    arrays = reader.read_all()
    check_sample_values(reader.path, arrays)
    return arrays

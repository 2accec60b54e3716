import numpy as np
import pytest

from envs.dataset import DatasetError, DatasetReader, DatasetWriter, Field, sample_fields


def small_fields():
    return {"x": Field("float32", (3, 2)), "flag": Field("bool", ()), "id": Field("int64", (3,))}


def batch(n, offset=0):
    return {"x": np.arange(n * 6, dtype=np.float32).reshape(n, 3, 2) + offset, "flag": np.arange(n) % 2 == 0,
            "id": np.arange(n * 3).reshape(n, 3) + offset}


def write(path, n=10, chunk=4):
    with DatasetWriter(path, small_fields(), {"note": "test"}, chunk_samples=chunk) as writer:
        writer.append(batch(n))
    return path


def test_round_trip_in_chunks(tmp_path):
    path = write(tmp_path / "a.citsim", n=10, chunk=4)
    reader = DatasetReader(path)
    assert len(reader) == 10 and [c["n_samples"] for c in reader.chunks] == [4, 4, 2]
    data = reader.read_all()
    for name, values in batch(10).items():
        np.testing.assert_array_equal(data[name], values)
    assert reader.metadata == {"note": "test"}


def test_truncated_file_is_refused(tmp_path):
    path = write(tmp_path / "a.citsim")
    raw = path.read_bytes()
    path.write_bytes(raw[: len(raw) // 2])
    with pytest.raises(DatasetError, match="truncated"):
        DatasetReader(path)


def test_corrupt_chunk_fails_its_checksum(tmp_path):
    path = write(tmp_path / "a.citsim")
    raw = bytearray(path.read_bytes())
    raw[20] ^= 0xFF
    path.write_bytes(bytes(raw))
    reader = DatasetReader(path)
    with pytest.raises(DatasetError, match="chunk 0 fails its checksum"):
        reader.read_chunk(0)


def test_other_files_are_refused(tmp_path):
    other = tmp_path / "b.citsim"
    other.write_bytes(b"PK\x03\x04 not ours")
    with pytest.raises(DatasetError, match="not a citsim dataset"):
        DatasetReader(other)
    with pytest.raises(DatasetError, match="no such"):
        DatasetReader(tmp_path / "missing.citsim")


def test_failed_write_leaves_nothing(tmp_path):
    path = tmp_path / "c.citsim"
    with pytest.raises(RuntimeError):
        with DatasetWriter(path, small_fields()) as writer:
            writer.append(batch(3))
            raise RuntimeError("crash mid-write")
    assert not path.exists() and not list(tmp_path.iterdir())


def test_batch_with_wrong_shape_is_rejected(tmp_path):
    with pytest.raises(DatasetError, match="'x'"):
        with DatasetWriter(tmp_path / "d.citsim", small_fields()) as writer:
            bad = batch(2)
            bad["x"] = np.zeros((2, 4, 2), np.float32)
            writer.append(bad)


def test_sample_schema_shapes():
    fields = sample_fields(8)
    assert fields["history"].shape == (8, 16, 5) and fields["future"].shape == (8, 25, 2)


def rewrite_footer(path, change):
    """Rewrite a file's footer through ``change(footer dict)``, with a matching checksum (a buggy writer)."""
    import hashlib
    import json
    import struct

    raw = path.read_bytes()
    tail = 8 + 32 + 9
    (length,) = struct.unpack("<Q", raw[-tail:-tail + 8])
    footer = json.loads(raw[-tail - length:-tail])
    change(footer)
    new = json.dumps(footer).encode()
    path.write_bytes(raw[:-tail - length] + new + struct.pack("<Q", len(new)) + hashlib.sha256(new).digest()
                     + raw[-9:])


def test_an_edited_footer_fails_its_checksum(tmp_path):
    path = write(tmp_path / "a.citsim")
    raw = path.read_bytes()
    path.write_bytes(raw.replace(b'"n_samples": 10', b'"n_samples": 12'))
    with pytest.raises(DatasetError, match="footer fails its checksum"):
        DatasetReader(path)


@pytest.mark.parametrize("change, message", [
    (lambda f: [c.pop("sha256") for c in f["chunks"]], "chunk 0 needs an integer offset and n_samples and a sha256"),
    (lambda f: f["chunks"][1].update(offset="x"), "chunk 1 needs"),
    (lambda f: f.update(n_samples=11), "n_samples 11 is not the chunks' sum"),
    (lambda f: f["chunks"].pop(), "the chunks cover"),
    (lambda f: f["fields"][0].update(dtype="float64"), "chunk 1 starts at byte 208, the data before it ends at 304"),
    (lambda f: f["fields"][0].update(dtype="object"), "field 'x' has dtype object"),
    (lambda f: f.pop("fields"), "malformed fields"),
    (lambda f: f.update(chunks={}), "chunks a list"),
])
def test_a_footer_that_lies_is_refused(tmp_path, change, message):
    path = write(tmp_path / "a.citsim")
    rewrite_footer(path, change)
    with pytest.raises(DatasetError, match=message):
        DatasetReader(path)


def test_version_1_files_are_still_read(tmp_path):
    import struct

    path = write(tmp_path / "a.citsim")
    raw = bytearray(path.read_bytes())
    raw[8:12] = struct.pack("<I", 1)
    path.write_bytes(bytes(raw[:-41] + raw[-9:]))  # version 1: no footer checksum
    np.testing.assert_array_equal(DatasetReader(path).read_all()["id"], batch(10)["id"])
    raw[8:12] = struct.pack("<I", 7)
    path.write_bytes(bytes(raw))
    with pytest.raises(DatasetError, match="format version 7; this citsim reads versions 1, 2, 3, 4"):
        DatasetReader(path)


def samples_file(path, fields=None, **values):
    from citsim.training.synthetic import synthetic_samples

    data = synthetic_samples(6, 0)
    fields = fields or sample_fields(8)
    for name, change in values.items():
        change(data[name])
    with DatasetWriter(path, fields) as writer:
        writer.append({k: data[k] if fields[k].shape == data[k].shape[1:] else np.zeros((6, *fields[k].shape))
                       for k in fields})
    return path


def with_field(name, dtype=None, shape=None):
    fields = sample_fields(8)
    f = fields[name]
    fields[name] = Field(dtype or f.dtype, shape or f.shape)
    return fields


@pytest.mark.parametrize("fields, message", [
    ({k: v for k, v in sample_fields(8).items() if k != "future_mask"}, r"fields missing \['future_mask'\]"),
    ({k: v for k, v in sample_fields(8).items() if k != "lateral_maneuver"}, r"missing \['lateral_maneuver'\]"),
    (with_field("history", shape=(8, 10, 5)), r"field 'history' is float32 \(8, 10, 5\) per sample, format version 4 "
                                              r"has float32 \(8, 16, 5\)"),
    (with_field("history_mask", dtype="int8"), "field 'history_mask' is int8"),
    (with_field("history", dtype="int32"), "field 'history' is int32"),
])
def test_sample_files_are_checked_against_the_schema(tmp_path, fields, message):
    from envs.dataset import read_samples

    with pytest.raises(DatasetError, match=message):
        read_samples(samples_file(tmp_path / "s.citsim", fields))


@pytest.mark.parametrize("name, change, message", [
    ("history", lambda a: a.__setitem__((3, 1, 2, 0), np.nan), "field 'history' has NaN or infinite values in 1 "
                                                               "sample.s., the first is sample 3"),
    ("future", lambda a: a.__setitem__((2, 0, 0, 0), np.inf), "field 'future' has NaN or infinite .* sample 2"),
    ("origin", lambda a: a.__setitem__((5, 0), -np.inf), "field 'origin'"),
    ("lateral_maneuver", lambda a: a.__setitem__((1, 1), 7), r"'lateral_maneuver' has labels outside 0..2 .* sample 1"),
    ("longitudinal_maneuver", lambda a: a.__setitem__((4, 0), -1), r"labels outside 0..1 .* sample 4"),
])
def test_bad_values_are_refused_naming_field_and_sample(tmp_path, name, change, message):
    from envs.dataset import read_samples

    with pytest.raises(DatasetError, match=message):
        read_samples(samples_file(tmp_path / "s.citsim", **{name: change}))


def test_two_writers_of_one_path_the_second_is_refused(tmp_path):
    from envs.fileio import OutputBusy

    path = tmp_path / "a.citsim"
    with DatasetWriter(path, small_fields()) as first:
        first.append(batch(3))
        with pytest.raises(OutputBusy, match="another `citsim collect or convert` is writing it"):
            DatasetWriter(path, small_fields()).__enter__()
    assert len(DatasetReader(path)) == 3 and sorted(p.name for p in tmp_path.iterdir()) == ["a.citsim"]


def test_a_killed_writers_temporary_file_is_removed_by_the_next(tmp_path):
    path = tmp_path / "a.citsim"
    (tmp_path / ".a.citsim.999999.tmp").write_bytes(b"half a file")
    (tmp_path / ".b.citsim.999999.tmp").write_bytes(b"another output's")
    write(path)
    assert sorted(p.name for p in tmp_path.iterdir()) == [".b.citsim.999999.tmp", "a.citsim"]


def test_sample_files_older_than_the_crash_frames_are_refused_with_advice(tmp_path):
    import struct

    from envs.dataset import read_samples

    path = samples_file(tmp_path / "s.citsim")
    raw = bytearray(path.read_bytes())
    raw[8:12] = struct.pack("<I", 3)
    path.write_bytes(bytes(raw))
    with pytest.raises(DatasetError, match="format version 3, which has no per-vehicle crash frames.*re-collect"):
        read_samples(path)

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

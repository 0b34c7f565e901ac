"""HDF5 round trip, atomicity and compatibility checks."""

import os

import h5py
import numpy as np
import pytest

from surfmnet.cache import FORMAT_VERSION, read_cache, read_h5, write_h5
from surfmnet.errors import InputError


def _sample():
    rng = np.random.default_rng(0)
    return {"verts": rng.normal(size=(10, 3)), "faces": np.arange(12).reshape(4, 3) % 10,
            "evals": np.arange(5.0), "evecs": rng.normal(size=(10, 5)), "shot": rng.random((10, 352))}


def test_round_trip_stores_float32_and_attrs(tmp_path):
    data = _sample()
    write_h5(tmp_path / "s.h5", data, {"format_version": FORMAT_VERSION, "params": {"k": 5}, "shape": "s"})
    back, attrs = read_h5(tmp_path / "s.h5")
    assert back["verts"].dtype == np.float32 and back["faces"].dtype == data["faces"].dtype
    np.testing.assert_allclose(back["evecs"], data["evecs"], rtol=1e-6)
    assert attrs["params"] == {"k": 5} and attrs["shape"] == "s"


def test_interrupted_write_leaves_no_file(tmp_path, monkeypatch):
    target = tmp_path / "s.h5"

    class Boom(RuntimeError):
        pass

    calls = {"n": 0}

    def exploding(self, name, *args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 3:
            raise Boom("killed mid-write")
        return h5py.Group.create_dataset(self, name, *args, **kwargs)

    monkeypatch.setattr(h5py.File, "create_dataset", exploding, raising=False)
    with pytest.raises(Boom):
        write_h5(target, _sample(), {"format_version": FORMAT_VERSION})
    assert not target.exists()
    assert os.listdir(tmp_path) == []  # no temporary left behind either


def test_existing_file_survives_failed_rewrite(tmp_path, monkeypatch):
    target = tmp_path / "s.h5"
    write_h5(target, {"a": np.ones(3)}, {"format_version": FORMAT_VERSION})
    monkeypatch.setattr(h5py.File, "create_dataset",
                        lambda *a, **k: (_ for _ in ()).throw(KeyboardInterrupt()), raising=False)
    with pytest.raises(KeyboardInterrupt):
        write_h5(target, {"a": np.zeros(3)}, {"format_version": FORMAT_VERSION})
    np.testing.assert_array_equal(read_h5(target)[0]["a"], np.ones(3))


def test_incompatible_caches_are_named(tmp_path):
    write_h5(tmp_path / "old.h5", _sample(), {"format_version": 0})
    with pytest.raises(InputError, match="format version"):
        read_h5(tmp_path / "old.h5")
    write_h5(tmp_path / "s.h5", _sample(), {"format_version": FORMAT_VERSION})
    with pytest.raises(InputError, match="5 eigenfunctions but 8"):
        read_cache(tmp_path / "s.h5", names=["evals", "evecs"], k=8)
    with pytest.raises(InputError, match="width 352, the model expects 64"):
        read_cache(tmp_path / "s.h5", names=["shot"], descriptor="shot", descriptor_dim=64)
    with pytest.raises(InputError, match="missing dataset"):
        read_cache(tmp_path / "s.h5", names=["wks"])
    (tmp_path / "junk.h5").write_bytes(b"not hdf5")
    with pytest.raises(InputError, match="not a readable HDF5"):
        read_h5(tmp_path / "junk.h5")
    with pytest.raises(InputError, match="does not exist"):
        read_h5(tmp_path / "missing.h5")
    data, _ = read_cache(tmp_path / "s.h5", names=["evals", "evecs"], k=3)
    assert data["evecs"].shape == (10, 3)

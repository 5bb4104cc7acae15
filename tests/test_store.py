import json
import os

import numpy as np
import pytest
from helpers import make_sequence

from xionet_sim.data.store import DatasetStore, read_sequence, write_sequence
from xionet_sim.errors import StoreError


def test_round_trip_and_manifest(tmp_path):
    store = DatasetStore(tmp_path / "ds", create=True, info={"kind": "test"})
    a = make_sequence(name="a")
    a.extras["contacts"] = np.zeros((len(a), 4), dtype=bool)
    store.add(a, "train")
    store.add(make_sequence(name="b", platform="quadruped"), "test")
    again = DatasetStore(tmp_path / "ds")
    assert again.names() == ["a", "b"] and again.names(split="test") == ["b"]
    b = again.load("a")
    for key, value in a.arrays().items():
        assert np.array_equal(value, b.arrays()[key]), key
    assert b.meta == a.meta and b.source == a.source and b.platform == "pedestrian"
    summary = again.summary()
    assert summary["sequences"] == 2 and set(summary["by_platform"]) == {"pedestrian", "quadruped"}


def test_same_content_same_bytes(tmp_path):
    write_sequence(tmp_path / "x.h5", make_sequence())
    write_sequence(tmp_path / "y.h5", make_sequence())
    assert (tmp_path / "x.h5").read_bytes() == (tmp_path / "y.h5").read_bytes()


def test_failed_write_leaves_nothing(tmp_path, monkeypatch):
    seq = make_sequence()
    seq.extras["bad"] = np.array([object()] * len(seq))  # h5py cannot store objects
    with pytest.raises(TypeError):
        write_sequence(tmp_path / "x.h5", seq)
    assert os.listdir(tmp_path) == []


def test_bad_store_errors(tmp_path):
    with pytest.raises(StoreError, match="manifest.json"):
        DatasetStore(tmp_path)
    (tmp_path / "manifest.json").write_text(json.dumps({"schema_version": 99, "sequences": []}))
    with pytest.raises(StoreError, match="schema_version"):
        DatasetStore(tmp_path)
    (tmp_path / "junk.h5").write_text("not hdf5")
    with pytest.raises(StoreError, match="junk.h5"):
        read_sequence(tmp_path / "junk.h5")


def test_written_files_and_folders_get_the_usual_permissions(tmp_path, monkeypatch):
    """Temporary names are created 0600/0700; what is renamed into place must not stay that way."""
    from xionet_sim.data import store as store_mod
    from xionet_sim.data.formats import ronin

    monkeypatch.setattr(store_mod, "_UMASK", 0o022)  # the umask the package read at import
    store = DatasetStore(tmp_path / "ds", create=True)
    store.add(make_sequence(name="a"), "train")
    ronin.write([make_sequence(name="b")], tmp_path / "ronin_b")
    for path in (tmp_path / "ds" / "manifest.json", tmp_path / "ds" / "sequences" / "a.h5"):
        assert path.stat().st_mode & 0o777 == 0o644, path
    assert (tmp_path / "ronin_b").stat().st_mode & 0o777 == 0o755
    for path in (tmp_path / "ronin_b").rglob("*"):
        assert path.stat().st_mode & 0o777 == (0o755 if path.is_dir() else 0o644), path

"""An outside format joins through ``formats.register_format`` and then converts, detects and
reports bad files like a built-in one; a module that breaks the contract is refused at once."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from xionet_sim.data import formats
from xionet_sim.data.convert import convert
from xionet_sim.data.store import DatasetStore
from xionet_sim.errors import ConfigError


@pytest.fixture
def fakecsv():
    formats.register_format("fakecsv", "helpers_fakeformat")
    yield "fakecsv"
    formats.FORMAT_MODULES.pop("fakecsv", None)
    formats.FORMATS.pop("fakecsv", None)


def _write(path, n=400, rate=200.0, columns=7):
    t = np.arange(n) / rate
    rows = np.zeros((n, columns))
    rows[:, 0] = t
    if columns == 7:
        rows[:, 3] = 0.1  # gz, rad/s
        rows[:, 6] = 9.81  # az, m/s^2
    np.savetxt(path, rows, delimiter=",", header="t,gx,gy,gz,ax,ay,az", comments="")


def test_a_registered_format_converts_and_is_detected(fakecsv, tmp_path):
    raw = tmp_path / "raw"
    raw.mkdir()
    _write(raw / "walk_a.imu.csv")
    _write(raw / "walk_b.imu.csv")
    assert fakecsv in formats.names()
    assert formats.detect_format(raw) == fakecsv
    report = convert(fakecsv, raw, tmp_path / "store", progress=False)
    assert report.written == 2 and not report.skipped
    store = DatasetStore(tmp_path / "store")
    seq = store.load("walk_a")
    assert np.allclose(seq.gyro[:, 2], 0.1) and np.allclose(seq.accel[:, 2], 9.81)
    assert store.info["source_format"] == fakecsv


def test_a_bad_file_of_a_registered_format_is_skipped_by_name(fakecsv, tmp_path):
    raw = tmp_path / "raw"
    raw.mkdir()
    _write(raw / "good.imu.csv")
    _write(raw / "bad.imu.csv", columns=5)
    report = convert(fakecsv, raw, tmp_path / "store", progress=False)
    assert report.written == 1
    assert [Path(s.path).name for s in report.skipped] == ["bad.imu.csv"]
    assert "columns" in report.skipped[0].reason


def test_a_module_that_breaks_the_contract_is_refused(tmp_path):
    with pytest.raises(ConfigError, match="lacks detect"):
        formats.register_format("broken", "helpers_fakesim")
    with pytest.raises(ConfigError, match="cannot be imported"):
        formats.register_format("missing", "no_such_module_here")
    with pytest.raises(ConfigError, match="already registered"):
        formats.register_format("tyrex", "helpers_fakeformat")
    assert "broken" not in formats.names() and "missing" not in formats.names()

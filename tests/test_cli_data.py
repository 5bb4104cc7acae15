"""``xionet-sim data info / convert / export`` through ``xionet_sim.cli.main``."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest
from helpers import make_sequence
from test_formats_go2csv import write_raw as write_go2

from xionet_sim.cli import main
from xionet_sim.data import formats
from xionet_sim.data.convert import HashSplit
from xionet_sim.data.formats import tlio
from xionet_sim.data.sequence import validate
from xionet_sim.data.store import DatasetStore
from xionet_sim.errors import ConfigError


def _one_line_error(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "error:" in err and "Traceback" not in err
    return err


def test_info_lists_the_eight_tyrex_recordings_and_sets_the_calibration_folder_aside(tyrex_root, capsys):
    assert main(["data", "info", str(tyrex_root), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["kind"] == "tyrex dataset" and out["totals"]["sequences"] == 8
    assert [(os.path.basename(s["path"]), s["kind"]) for s in out["skipped"]] == [("calib_gyr_Nexus5_d1", "not a recording")]
    for row in out["sequences"]:
        assert row["rate_hz"] == pytest.approx(200.0 if "Nexus5" in row["name"] else 100.0, rel=0.03)
        assert 115 < row["duration_s"] < 135 and row["ground_truth"]
    assert main(["data", "info", str(tyrex_root)]) == 0
    table = capsys.readouterr().out
    assert "Thibaud_iPhone5_NoDist_Swinging" in table and "total: 8 sequence(s)" in table
    assert "skipped (not a recording)" in table and "calib_gyr_Nexus5_d1" in table


def test_convert_tyrex_writes_a_valid_store_and_resumes(tyrex_root, tmp_path, capsys):
    dst = tmp_path / "tyrex_store"
    assert main(["data", "convert", "--from", "tyrex", str(tyrex_root), str(dst)]) == 0
    store = DatasetStore(dst)
    assert len(store) == 8
    assert store.info["source_format"] == "tyrex" and store.info["conversion"]["rate_hz"] == 200.0
    for seq in store:
        validate(seq)
        assert seq.rate_hz == pytest.approx(200.0)
        assert seq.meta["native_rate_hz"] in (pytest.approx(198.6, abs=1), pytest.approx(101.0, abs=1))
        assert store.entries[seq.name].split == HashSplit(seed=0)(seq.name)
    capsys.readouterr()
    assert main(["data", "convert", "--from", "tyrex", str(tyrex_root), str(dst)]) == 0
    assert "skipped 8" in capsys.readouterr().out
    assert main(["data", "info", str(dst), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["kind"] == "native store" and {r["carrying_mode"] for r in out["sequences"]} == {
        "texting", "front_pocket", "swinging", "back_pocket", "ar", "running_hand", "phoning", "running_pocket"}


def test_convert_go2_resamples_and_info_reads_a_sequence_file(tmp_path, capsys):
    write_go2(tmp_path / "raw", name="a")
    write_go2(tmp_path / "raw", name="b")
    dst = tmp_path / "store"
    assert main(["data", "convert", "--from", "go2csv", str(tmp_path / "raw"), str(dst), "--split", "val"]) == 0
    store = DatasetStore(dst)
    assert store.names(split="val") == ["a", "b"]
    umask = os.umask(0)
    os.umask(umask)
    assert dst.stat().st_mode & 0o777 == 0o777 & ~umask  # not the 0700 of its temporary name
    seq = store.load("a")
    assert seq.rate_hz == pytest.approx(200.0) and seq.meta["native_rate_hz"] == pytest.approx(100.0)
    assert seq.platform == "quadruped" and seq.body_p is not None
    capsys.readouterr()
    assert main(["data", "info", str(dst / "sequences" / "a.h5"), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["sequences"][0]["name"] == "a"


def _raw_with_one_bad_recording(tmp_path):
    write_go2(tmp_path / "raw", name="a")
    bad = write_go2(tmp_path / "raw", name="b")
    lines = (bad / "imu.csv").read_text().splitlines()
    cells = lines[40].split(",")
    cells[4] = "nan"
    lines[40] = ",".join(cells)
    (bad / "imu.csv").write_text("\n".join(lines) + "\n")
    return tmp_path / "raw"


def test_strict_convert_with_a_bad_recording_leaves_no_destination(tmp_path, capsys):
    raw = _raw_with_one_bad_recording(tmp_path)
    dst = tmp_path / "store"
    assert main(["data", "convert", "--strict", "--from", "go2csv", str(raw), str(dst)]) == 2
    err = _one_line_error(capsys)
    assert "imu.csv" in err and "'accel'" in err
    assert not dst.exists()
    assert [p.name for p in tmp_path.iterdir()] == ["raw"]  # no temporary folder left either


def test_default_convert_reports_a_bad_recording_and_converts_the_rest(tmp_path, capsys):
    raw = _raw_with_one_bad_recording(tmp_path)
    dst = tmp_path / "store"
    assert main(["data", "convert", "--from", "go2csv", str(raw), str(dst)]) == 0
    out = capsys.readouterr().out
    assert "skipped (failed)" in out and "b/imu.csv" in out and "'accel'" in out and "1 failed" in out
    assert [s.name for s in DatasetStore(dst)] == ["a"]
    assert main(["data", "info", str(raw), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert [r["name"] for r in info["sequences"]] == ["a"] and info["skipped"][0]["kind"] == "failed"
    assert main(["data", "info", "--strict", str(raw)]) == 2
    assert "b/imu.csv" in capsys.readouterr().out


@pytest.mark.parametrize("argv, needle", [
    (["data", "convert", "--from", "tlio", "MISSING", "OUT"], "MISSING"),
    (["data", "info", "does/not/exist"], "does/not/exist"),
    (["data", "convert", "--from", "go2csv", "RAW", "OUT", "--option", "speed=3"], "speed"),
])
def test_bad_invocations_exit_2_with_one_line(tmp_path, capsys, monkeypatch, argv, needle):
    monkeypatch.chdir(tmp_path)
    write_go2(tmp_path / "RAW", name="a")
    assert main(argv) == 2
    assert needle in _one_line_error(capsys)
    assert not (tmp_path / "OUT").exists()


def test_info_on_unknown_layout_is_a_clear_error(tmp_path, capsys):
    (tmp_path / "junk").mkdir()
    (tmp_path / "junk" / "notes.txt").write_text("hello")
    assert main(["data", "info", str(tmp_path / "junk")]) == 2
    assert "--format" in _one_line_error(capsys)


def test_auto_split_is_deterministic_and_seeded():
    names = [f"seq_{i:03d}" for i in range(300)]
    splits = [HashSplit(seed=0)(n) for n in names]
    assert splits == [HashSplit(seed=0)(n) for n in names]
    share = {s: splits.count(s) / len(splits) for s in ("train", "val", "test")}
    assert 0.6 < share["train"] < 0.8 and 0.08 < share["val"] < 0.22 and 0.08 < share["test"] < 0.22
    assert [HashSplit(seed=1)(n) for n in names] != splits


def test_tlio_declared_splits_win_under_auto_and_export_round_trips(tmp_path, capsys):
    seqs = [make_sequence(n=400, seed=i, name=f"walk_{i}") for i in range(3)]
    tlio.write(seqs, tmp_path / "tlio_raw", splits={"walk_0": "train", "walk_1": "val", "walk_2": "test"})
    dst = tmp_path / "store"
    assert main(["data", "convert", "--from", "tlio", str(tmp_path / "tlio_raw"), str(dst)]) == 0
    store = DatasetStore(dst)
    assert {n: store.entries[n].split for n in store.names()} == {"walk_0": "train", "walk_1": "val", "walk_2": "test"}
    assert main(["data", "export", "--to", "tlio", str(dst), str(tmp_path / "tlio_out")]) == 0
    back = {s.name: s for s in tlio.read(tmp_path / "tlio_out")}
    assert {n: s.meta["split"] for n, s in back.items()} == {"walk_0": "train", "walk_1": "val", "walk_2": "test"}
    np.testing.assert_allclose(back["walk_1"].accel, store.load("walk_1").accel, atol=1e-9)
    assert main(["data", "export", "--to", "ronin", str(dst), str(tmp_path / "ronin_out")]) == 0
    assert formats.detect_format(tmp_path / "ronin_out") == "ronin"


def test_unknown_format_names_the_known_ones():
    with pytest.raises(ConfigError, match="tyrex, ronin, tlio, grandtour, go2csv, euroc"):
        formats.get_format("kitti")

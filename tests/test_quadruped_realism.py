"""The quadruped realism figures on closed-form signals, and ``realism --platform quadruped``
end to end on a Go2-style CSV log."""

from __future__ import annotations

import json

import numpy as np
import pytest

from xionet_sim.cli import main
from xionet_sim.data.formats import go2csv
from xionet_sim.data.sequence import ImuSequence
from xionet_sim.eval import quadruped_realism as qr

RATE = qr.ANALYSIS_RATE_HZ


def _trot_like(seconds=30.0, f_gait=4.0, bounce=4.0, vib=2.0, f_vib=31.7, seed=0, name="trot"):
    """|accel| = 9.81 + a 4 Hz bounce + a 31.7 Hz vibration, all along z; gyro a 2 Hz roll rate."""
    t = np.arange(0, seconds, 1 / RATE)
    rng = np.random.default_rng(seed)
    az = 9.81 + bounce * np.sin(2 * np.pi * f_gait * t) + vib * np.sin(2 * np.pi * f_vib * t + 0.3)
    accel = np.column_stack([0.01 * rng.standard_normal(t.size), 0.01 * rng.standard_normal(t.size), az])
    gyro = np.column_stack([0.5 * np.sin(2 * np.pi * 2.0 * t), np.zeros_like(t), np.zeros_like(t)])
    return ImuSequence(name=name, t=t, gyro=gyro, accel=accel, platform="quadruped")


def test_figures_of_a_closed_form_trot():
    s = qr.quadruped_stats([_trot_like()])
    assert s.dominant_hz == pytest.approx(4.0, abs=0.05)
    # variance shares of two sinusoids: A^2 / 2 each
    assert s.vibration_share == pytest.approx(2.0**2 / (2.0**2 + 4.0**2), abs=0.02)
    # percentiles of |a| = 9.81 + 4 sin(.) + 2 sin(.) lie inside 9.81 +- 6
    assert 3.81 < s.accel_p5 < 9.81 < s.accel_p95 < 15.81
    assert s.accel_p50 == pytest.approx(9.81, abs=0.2)
    # |0.5 sin| has median 0.5 sin(pi/4) and 95th percentile 0.5 sin(0.95 pi/2)
    assert s.gyro_p50 == pytest.approx(0.5 * np.sin(np.pi / 4), abs=0.01)
    assert s.gyro_p95 == pytest.approx(0.5 * np.sin(0.95 * np.pi / 2), abs=0.01)


def test_compare_passes_inside_the_tolerance_and_names_what_fails():
    real = qr.quadruped_stats([_trot_like()])
    close = qr.compare(real, qr.quadruped_stats([_trot_like(bounce=4.2, seed=1)]))
    assert close["passed"], close["relative_error"]
    smooth = qr.compare(real, qr.quadruped_stats([_trot_like(vib=0.3, f_gait=5.5, seed=2)]))
    failed = {k for k, ok in smooth["checks"].items() if not ok}
    assert failed == {"vibration_share_within_25pct", "dominant_hz_within_25pct"}


def test_realism_quadruped_command_on_a_go2_csv_log(tmp_path, capsys):
    real = [_trot_like(seconds=20.0, name="go1_trot_a"), _trot_like(seconds=20.0, seed=3, name="go1_trot_b")]
    go2csv.write(real, tmp_path / "log")
    out = tmp_path / "out"
    rc = main(["realism", "--platform", "quadruped", "--real", str(tmp_path / "log"), "--out", str(out),
               "--sequences", "1", "--duration", "12"])
    assert rc == 0
    report = json.loads((out / "realism.json").read_text())
    q = report["quadruped"]
    assert q["real_sequences"] == ["go1_trot_a", "go1_trot_b"]
    assert q["real"]["dominant_hz"] == pytest.approx(4.0, abs=0.1)
    assert set(q["relative_error"]) == set(qr.FIGURES)
    assert q["protocol"]["robot"] == "go2" and q["protocol"]["gait"] == "trot"
    # a simulated Go2 trot: the footfall peak of a trot (twice the gait frequency) and impacts
    assert 4.0 < q["sim"]["dominant_hz"] < 7.0
    assert q["sim"]["vibration_share"] > 0.1
    text = capsys.readouterr().out
    assert "quadruped figures pass" in text and "vibration_share" in text
    # --strict turns a failing comparison into exit 1; the store of the simulated side can be given instead
    rc = main(["realism", "--platform", "quadruped", "--real", str(tmp_path / "log"), "--out", str(out),
               "--sim", str(tmp_path / "log"), "--strict"])
    assert rc == 0  # the log against itself passes every figure


def test_realism_quadruped_refuses_what_it_cannot_read(tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    rc = main(["realism", "--platform", "quadruped", "--real", str(tmp_path / "empty"), "--out", str(tmp_path / "o")])
    assert rc == 2
    err = capsys.readouterr().err
    assert "empty" in err and "known format" in err
    assert not (tmp_path / "o" / "realism.json").exists()


def test_simulated_go2_trots_match_the_real_go1_figures():
    """Issue 15's acceptance check for robots: ten simulated Go2 trots (seeds 0-4, flat and
    rough, 25 s, the bench's default set) against the real Go1 trot, every figure within 25 %.
    Other seed sets of ten scatter by several points (seeds 100-104: 7 of 7; 200-204: 6 of 7,
    the dominant frequency +27 %); before the longer trot cycle, the stance bob and the
    compliant IMU mount this set gave 4 of 7 (|accel| p95 -29 %, |gyro| p50 -27 %, 5.8 Hz)."""
    from xionet_sim.sim import quadruped

    seqs = [quadruped.simulate_sequence("go2", 25.0, seed, "mems", {"scenario": "forward", "gait": "trot", "terrain": terrain})
            for terrain in ("flat", "rough") for seed in range(5)]
    result = qr.compare(qr.GO1_TROT, qr.quadruped_stats(seqs))
    assert all(result["checks"].values()), result["relative_error"]

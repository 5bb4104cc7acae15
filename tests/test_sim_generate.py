"""Dataset generator with a fake analytic simulator: determinism, resuming, splits, manifest, errors."""

from __future__ import annotations

import hashlib
import json
import os
import sys
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from helpers_fakesim import ENTRY_POINT

from xionet_sim import __version__
from xionet_sim.cli import main
from xionet_sim.data.store import DatasetStore
from xionet_sim.errors import ConfigError, StoreError
from xionet_sim.sim import generate as gen
from xionet_sim.sim.generate import GenerateConfig, generate, sequence_seed, split_of

DURATION = 3.0


def config(out, **kw) -> GenerateConfig:
    base = {"platform": "fake", "sequences": 3, "duration": DURATION, "imu": "mems", "seed": 42, "out": str(out)}
    base.update(kw)
    return GenerateConfig(**base)


def test_same_bytes_whatever_the_worker_count(fake, tmp_path):
    one = generate(config(tmp_path / "w1", workers=1), progress=False)
    two = generate(config(tmp_path / "w2", workers=2), progress=False)
    assert one.names() == two.names() == ["fake_00000", "fake_00001", "fake_00002"]
    for name in one.names():
        assert one.path_of(name).read_bytes() == two.path_of(name).read_bytes(), name
    assert one.path_of("fake_00000").read_bytes() != one.path_of("fake_00001").read_bytes()


def test_resume_skips_stored_sequences(fake, tmp_path):
    out = tmp_path / "store"
    generate(config(out, sequences=2), progress=False)
    store = DatasetStore(out)
    stamps = {n: store.path_of(n).stat().st_mtime_ns for n in store.names()}
    assert len(fake()) == 2
    store = generate(config(out, sequences=4), progress=False)
    calls = fake()
    assert len(calls) == 4  # two new runs only
    assert [int(s) for s in calls[2:]] == [sequence_seed(42, i) for i in (2, 3)]
    for name, stamp in stamps.items():
        assert store.path_of(name).stat().st_mtime_ns == stamp
    assert store.names() == [f"fake_0000{i}" for i in range(4)]
    run = gen.last_run(out)
    assert run["skipped"] == 2 and run["generated"] == 2 and run["damaged"] == 0
    assert "last_run" not in store.info  # counters stay out of the manifest
    # a re-run with nothing to do simulates nothing
    generate(config(out, sequences=4), progress=False)
    assert len(fake()) == 4


def test_different_parameters_are_refused_unless_overwrite(fake, tmp_path):
    out = tmp_path / "store"
    generate(config(out, sequences=1), progress=False)
    with pytest.raises(StoreError, match="field 'duration' is 3.0 there, 4.0 here"):
        generate(config(out, sequences=1, duration=4.0), progress=False)
    with pytest.raises(StoreError, match="field 'options'"):
        generate(config(out, sequences=1, options={"radius": 2.0}), progress=False)
    store = generate(config(out, sequences=1, duration=4.0, overwrite=True), progress=False)
    assert store.load("fake_00000").duration == pytest.approx(4.0, abs=0.01)
    assert store.info["generation"]["duration"] == 4.0


def test_splits_are_by_index_stable_and_proportional(fake, tmp_path):
    counts = Counter(split_of(i) for i in range(100))
    assert abs(counts["train"] - 70) <= 2 and abs(counts["val"] - 15) <= 2 and abs(counts["test"] - 15) <= 2
    for n in (7, 20, 40):
        c = Counter(split_of(i) for i in range(n))
        assert abs(c["train"] - 0.7 * n) <= 2, (n, c)
    assert Counter(split_of(i, (0.5, 0.5, 0.0)) for i in range(50))["test"] == 0
    store = generate(config(tmp_path / "s", sequences=8), progress=False)
    assert {n: store.entries[n].split for n in store.names()} == {f"fake_{i:05d}": split_of(i) for i in range(8)}
    assert set(store.summary()["by_split"]) == {"train", "val", "test"}


def test_manifest_records_parameters_versions_and_seeds(fake, tmp_path):
    store = generate(config(tmp_path / "m", sequences=2, options={"radius": 3.0}, workers=1), progress=False)
    manifest = json.loads((tmp_path / "m" / "manifest.json").read_text())
    g = manifest["info"]["generation"]
    for key, value in {"platform": "fake", "duration": DURATION, "imu": "mems", "seed": 42, "options": {"radius": 3.0},
                       "splits": [0.7, 0.15, 0.15], "simulator": ENTRY_POINT, "xionet_sim_version": __version__,
                       "sequences": 2}.items():
        assert g[key] == value, key
    assert g["imu_spec"]["gyro_noise_density"] == pytest.approx(0.014 * np.pi / 180)
    assert g["imu_spec"]["gyro_range"] == pytest.approx(2000 * np.pi / 180)
    assert len(g["fingerprint"]) == 16
    assert gen.last_run(tmp_path / "m")["versions"]["numpy"] == np.__version__
    for i, name in enumerate(store.names()):
        src = store.entries[name].source
        assert src["index"] == i and src["seed"] == sequence_seed(42, i) and src["attempt"] == 0
        assert src["generation"] == g["fingerprint"] and src["simulator"] == ENTRY_POINT
        seq = store.load(name)
        assert seq.name == name and seq.meta["imu_preset"] == "mems" and seq.rate_hz == pytest.approx(200.0)


def test_sequence_seed_is_the_seedsequence_child():
    child = np.random.SeedSequence(7).spawn(4)[3].spawn(2)[1]
    assert sequence_seed(7, 3, 1) == int(child.generate_state(1, np.uint64)[0] >> np.uint64(1))
    assert len({sequence_seed(7, i, a) for i in range(50) for a in range(3)}) == 150


def test_falls_are_retried_with_new_seeds_and_recorded(fake, tmp_path):
    store = generate(config(tmp_path / "f", sequences=6, options={"fall_below": 2}, max_attempts=6), progress=False)
    assert len(store) == 6
    retried = 0
    for name in store.names():
        src = store.entries[name].source
        assert src["seed"] % 4 >= 2  # the kept run did not fall
        assert src["seed"] == sequence_seed(42, src["index"], src["attempt"])
        assert [f["attempt"] for f in src["failed_attempts"]] == list(range(src["attempt"]))
        for f in src["failed_attempts"]:
            assert f["seed"] % 4 < 2 and "fake fall" in f["error"]
        retried += bool(src["failed_attempts"])
    assert retried > 0


def test_invalid_simulator_output_counts_as_a_failed_attempt(fake, tmp_path):
    store = generate(config(tmp_path / "nan", sequences=1, options={"nan_gyro": True}, max_attempts=2), progress=False)
    assert len(store) == 0
    errors = [f["error"] for f in store.info["failed"]["fake_00000"]]
    assert len(errors) == 2 and all("field 'gyro'" in e and "non-finite" in e for e in errors)


def test_sequence_failing_every_attempt_is_left_out_and_cli_exits_1(fake, tmp_path, capsys):
    out = tmp_path / "always"
    rc = main(["generate", "--platform", "fake", "--sequences", "2", "--duration", "3", "--imu", "mems", "--seed", "1",
               "--out", str(out), "--option", "fall_below=4", "--max-attempts", "2", "--no-progress"])
    assert rc == 1
    store = DatasetStore(out)
    assert len(store) == 0
    assert sorted(store.info["failed"]) == ["fake_00000", "fake_00001"]
    assert [f["attempt"] for f in store.info["failed"]["fake_00000"]] == [0, 1]
    assert "failed after every attempt" in capsys.readouterr().out


def test_cli_generates_and_reports(fake, tmp_path, capsys):
    out = tmp_path / "cli"
    rc = main(["generate", "--platform", "fake", "--sequences", "2", "--duration", "3", "--imu", "phone", "--seed", "5",
               "--out", str(out), "--workers", "1", "--option", "radius=2.5", "--no-progress"])
    assert rc == 0
    text = capsys.readouterr().out
    assert "2 generated, 0 skipped, 0 failed" in text
    store = DatasetStore(out)
    assert store.info["generation"]["options"] == {"radius": 2.5}
    assert store.load("fake_00001").rate_hz == pytest.approx(200.0)  # 100 Hz phone resampled


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--option", "colour=red"], "unknown field"),
        (["--option", "novalue"], "KEY=VALUE"),
        (["--platform", "submarine"], "known platforms"),
        (["--imu", "navigation-grade"], "known presets"),
        (["--duration", "-1"], "duration"),
        (["--splits", "0.5", "0.5", "0.5"], "splits"),
    ],
)
def test_bad_options_error_cleanly(fake, tmp_path, capsys, argv, message):
    out = tmp_path / "bad"
    base = ["generate", "--platform", "fake", "--sequences", "1", "--duration", "3", "--out", str(out), "--no-progress"]
    assert main(base + argv) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1
    assert not (out / "sequences").exists()
    assert fake() == []


def test_bad_option_stops_worker_runs_too(fake, tmp_path, monkeypatch):
    """An error raised inside a worker (not caught up front) reaches the caller as itself."""
    monkeypatch.setattr("helpers_fakesim.check_options", lambda platform, options: None)
    with pytest.raises(ConfigError, match="unknown field"):
        generate(config(tmp_path / "w", sequences=2, workers=2, options={"colour": "red"}), progress=False)
    assert not (tmp_path / "w").exists()  # a store that got no sequence is removed, so a fixed re-run is not refused
    assert len(generate(config(tmp_path / "w", sequences=1), progress=False)) == 1


def test_ray_backend_is_optional(fake, tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # as if not installed (the dev extra installs it)
    with pytest.raises(ConfigError, match=r"xionet-sim\[ray\]"):
        generate(config(tmp_path / "r", sequences=1, backend="ray"), progress=False)


def test_ray_backend_writes_the_store_the_process_backend_writes(fake, tmp_path, monkeypatch):
    """A local Ray instance limited to 2 CPUs, started and stopped by generate: same files,
    same manifest, byte for byte, as the process backend (in this process: the worker count
    does not change the bytes, test_same_bytes_whatever_the_worker_count)."""
    ray = pytest.importorskip("ray", reason="ray is not installed (the optional 'ray' extra); the Ray backend is untested here")
    monkeypatch.delenv("RAY_ADDRESS", raising=False)  # a local instance, never a cluster the machine may know of
    tests_dir = str(Path(__file__).resolve().parent)  # Ray's workers import the fake simulator from here
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join(p for p in (tests_dir, os.environ.get("PYTHONPATH")) if p))
    by_process = generate(config(tmp_path / "proc", sequences=3, duration=2.0, workers=1), progress=False)
    by_ray = generate(config(tmp_path / "ray", sequences=3, duration=2.0, workers=2, backend="ray"), progress=False)
    assert not ray.is_initialized()  # the instance generate started ended with the call
    assert gen.last_run(by_ray.root)["backend"] == "ray" and gen.last_run(by_ray.root)["generated"] == 3

    def digest(root: Path) -> dict[str, str]:
        files = sorted(p for p in root.rglob("*") if p.is_file() and p.name != gen.LAST_RUN)
        return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest() for p in files}

    assert digest(by_ray.root) == digest(by_process.root)
    assert "manifest.json" in digest(by_ray.root) and len(digest(by_ray.root)) == 4


def test_ray_joins_the_cluster_named_by_flag_or_environment(fake, tmp_path, monkeypatch, capsys):
    """--ray-address, else $RAY_ADDRESS, goes to ray.init(address=...) without local resources;
    a cluster that cannot be reached is one ConfigError naming the address, and leaves no store."""
    ray = pytest.importorskip("ray", reason="ray is not installed (the optional 'ray' extra)")
    calls = []

    def unreachable(**kwargs):
        calls.append(kwargs)
        raise ConnectionError("no cluster answers")

    monkeypatch.setattr(ray, "init", unreachable)
    monkeypatch.setattr(ray, "is_initialized", lambda: False)
    monkeypatch.setenv("RAY_ADDRESS", "ray://env-head:10001")
    with pytest.raises(ConfigError, match=r"field 'ray_address' is 'ray://env-head:10001': cannot connect"):
        generate(config(tmp_path / "a", sequences=1, backend="ray"), progress=False)
    rc = main(["generate", "--platform", "fake", "--sequences", "1", "--duration", "3", "--imu", "mems", "--out",
               str(tmp_path / "b"), "--backend", "ray", "--ray-address", "ray://flag-head:10001", "--no-progress"])
    assert rc == 2 and "ray://flag-head:10001" in capsys.readouterr().err
    assert calls == [{"address": "ray://env-head:10001", "log_to_driver": False},
                     {"address": "ray://flag-head:10001", "log_to_driver": False}]
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()
    with pytest.raises(ConfigError, match="field 'ray_address'"):
        generate(config(tmp_path / "c", sequences=1, backend="ray", ray_address=" "), progress=False)


def test_a_ray_worker_with_other_versions_is_refused():
    here = {"xionet_sim": "0.1.0", "numpy": "2.4.6", "mujoco": "4.1.0"}
    gen.check_worker_versions(here, dict(here))
    with pytest.raises(ConfigError, match=r"mujoco 4.0.0 there, 4.1.0 here"):
        gen.check_worker_versions(here, {**here, "mujoco": "4.0.0"})
    with pytest.raises(ConfigError, match=r"numpy missing there"):
        gen.check_worker_versions(here, {"xionet_sim": "0.1.0", "mujoco": "4.1.0"})


def test_registry_entry_points():
    assert gen.SIMULATORS["go2"] == gen.SIMULATORS["anymal"] == "xionet_sim.sim.quadruped:simulate_sequence"
    assert gen.SIMULATORS["pedestrian"] == "xionet_sim.sim.pedestrian:simulate_sequence"
    with pytest.raises(ConfigError, match="module:function"):
        gen.register_simulator("x", "no_colon_here")
    with pytest.raises(ConfigError, match="cannot be imported"):
        gen.load_simulator("xionet_sim.sim.not_a_module:simulate_sequence")

"""Fault injection: every failure of issue #16 once, so that none comes back.

1. damaged or missing store files (generate resume, convert, data info, data verify [--repair]);
2. worker processes and the resource tracker outliving a signalled parent, tracebacks from
   workers interrupted during start-up, a second Ctrl-C;
3. NaN / wrong-shaped actions in the quadruped environments;
4. the CLI error boundary (OSError, UnicodeDecodeError, JSON of the wrong type, --debug) and
   input checks (seed, sequences, duration, --out);
5. ``train --resume`` without ``last.pt``;
6. suites validated whole before any work;
7. corrupt checkpoints in one line.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from helpers import make_sequence
from helpers_fakesim import ENTRY_POINT
from test_formats_go2csv import write_raw as write_go2

from xionet_sim.cli import main
from xionet_sim.data.store import DatasetStore
from xionet_sim.errors import BenchmarkError, ConfigError, DataFormatError, ModelError
from xionet_sim.sim import generate as gen

REPO = Path(__file__).resolve().parents[1]
TESTS = Path(__file__).resolve().parent
DURATION = 3.0
FAKE_CLI = (f"import sys; from xionet_sim.sim import generate as g; g.SIMULATORS['fake'] = {ENTRY_POINT!r}; "
            "from xionet_sim.cli import main; sys.exit(main(sys.argv[1:]))")


def _config(out, **kw) -> gen.GenerateConfig:
    base = {"platform": "fake", "sequences": 3, "duration": DURATION, "imu": "mems", "seed": 42, "out": str(out)}
    return gen.GenerateConfig(**{**base, **kw})


def _one_line_error(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "error:" in err and "Traceback" not in err, err
    return err


def _truncate(path: Path) -> None:
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])


# ---- 1. the manifest is trusted, the files are checked ------------------------------------------

def test_manifest_records_size_and_sha256_of_each_file(tmp_path):
    import hashlib

    store = DatasetStore(tmp_path / "s", create=True)
    entry = store.add(make_sequence(name="a"), "train")
    data = (tmp_path / "s" / entry.file).read_bytes()
    assert entry.size == len(data) and entry.sha256 == hashlib.sha256(data).hexdigest()
    assert DatasetStore(tmp_path / "s").entries["a"].sha256 == entry.sha256 and store.verify() == []


def test_generate_resume_regenerates_a_truncated_file(fake, tmp_path):
    out = tmp_path / "g"
    store = gen.generate(_config(out), progress=False)
    original = store.path_of("fake_00001").read_bytes()
    manifest = (out / "manifest.json").read_bytes()
    _truncate(store.path_of("fake_00001"))
    gen.generate(_config(out), progress=False)
    run = gen.last_run(out)
    assert run["generated"] == 1 and run["skipped"] == 2 and run["damaged"] == 1
    assert "fake_00001" in run["damaged_files"]
    assert (out / "sequences" / "fake_00001.h5").read_bytes() == original
    assert (out / "manifest.json").read_bytes() == manifest  # same seed, same bytes, same digest


def test_generate_resume_regenerates_a_missing_file(fake, tmp_path):
    out = tmp_path / "g"
    store = gen.generate(_config(out, sequences=2), progress=False)
    store.path_of("fake_00000").unlink()
    gen.generate(_config(out, sequences=2), progress=False)
    assert gen.last_run(out)["damaged"] == 1 and DatasetStore(out).verify() == []


def test_resuming_a_finished_generate_leaves_the_manifest_byte_identical(fake, tmp_path):
    out = tmp_path / "g"
    gen.generate(_config(out, sequences=2), progress=False)
    before = (out / "manifest.json").read_bytes()
    stamp = (out / "manifest.json").stat().st_mtime_ns
    gen.generate(_config(out, sequences=2, workers=1), progress=False)
    assert (out / "manifest.json").read_bytes() == before
    assert (out / "manifest.json").stat().st_mtime_ns == stamp  # not even rewritten
    assert gen.last_run(out)["skipped"] == 2 and len(fake()) == 2


def test_convert_into_an_existing_store_converts_a_damaged_file_again(tmp_path, capsys):
    write_go2(tmp_path / "raw", name="a")
    write_go2(tmp_path / "raw", name="b")
    dst = tmp_path / "store"
    assert main(["data", "convert", "--from", "go2csv", str(tmp_path / "raw"), str(dst)]) == 0
    good = (dst / "sequences" / "a.h5").read_bytes()
    _truncate(dst / "sequences" / "a.h5")
    capsys.readouterr()
    assert main(["data", "convert", "--from", "go2csv", str(tmp_path / "raw"), str(dst)]) == 0
    out = capsys.readouterr().out
    assert "1 stored file(s) were missing or damaged" in out and "wrote 1 sequence(s), skipped 1 already present" in out
    assert (dst / "sequences" / "a.h5").read_bytes() == good and DatasetStore(dst).verify() == []


def test_data_info_reports_damaged_and_missing_files_and_exits_1(tmp_path, capsys):
    store = DatasetStore(tmp_path / "s", create=True)
    for name in ("a", "b", "c"):
        store.add(make_sequence(name=name), "train")
    _truncate(store.path_of("a"))
    store.path_of("b").unlink()
    assert main(["data", "info", str(tmp_path / "s")]) == 1
    out = capsys.readouterr().out
    assert "damaged: a:" in out and "missing: b:" in out and "2 sequence file(s) missing or damaged" in out
    assert main(["data", "info", "--json", str(tmp_path / "s")]) == 1
    rows = {r["name"]: r["status"] for r in json.loads(capsys.readouterr().out)["sequences"]}
    assert rows == {"a": "damaged", "b": "missing", "c": "ok"}


def test_verify_repair_drops_damaged_entries_of_a_converted_store(tmp_path, capsys):
    store = DatasetStore(tmp_path / "s", create=True)
    for name in ("a", "b"):
        store.add(make_sequence(name=name), "train")
    assert main(["data", "verify", str(tmp_path / "s")]) == 0
    (tmp_path / "s" / "sequences" / "a.h5").write_bytes(b"\0" * store.entries["a"].size)  # same size, other bytes
    capsys.readouterr()
    assert main(["data", "verify", str(tmp_path / "s")]) == 1
    assert "damaged: a:" in capsys.readouterr().out and "sha256" in store.check("a").detail
    assert main(["data", "verify", "--repair", str(tmp_path / "s")]) == 0
    assert "dropped a (damaged)" in capsys.readouterr().out
    again = DatasetStore(tmp_path / "s")
    assert again.names() == ["b"] and not (tmp_path / "s" / "sequences" / "a.h5").exists()


def test_verify_repair_regenerates_a_generated_store(fake, tmp_path, capsys):
    out = tmp_path / "g"
    store = gen.generate(_config(out, sequences=2), progress=False)
    original = store.path_of("fake_00001").read_bytes()
    store.path_of("fake_00001").unlink()
    assert main(["data", "verify", "--repair", "--no-progress", str(out)]) == 0
    assert "regenerated fake_00001" in capsys.readouterr().out
    assert (out / "sequences" / "fake_00001.h5").read_bytes() == original


def test_schema_1_store_without_checksums_still_reads_and_verifies(tmp_path):
    store = DatasetStore(tmp_path / "s", create=True)
    store.add(make_sequence(name="a"), "train")
    manifest = json.loads((tmp_path / "s" / "manifest.json").read_text())
    manifest["schema_version"] = 1
    for e in manifest["sequences"]:
        del e["size"], e["sha256"]
    (tmp_path / "s" / "manifest.json").write_text(json.dumps(manifest))
    old = DatasetStore(tmp_path / "s")
    assert old.verify() == [] and old.entries["a"].sha256 is None
    _truncate(old.path_of("a"))
    assert [p.kind for p in old.verify()] == ["damaged"]


# ---- 2. workers die with their parent ------------------------------------------------------

def _descendants(pid: int) -> list[int]:
    """Child pids, recursively (psutil when installed, else /proc)."""
    try:
        import psutil
    except ModuleNotFoundError:
        out, frontier = [], [pid]
        while frontier:
            parent = frontier.pop()
            for status in Path("/proc").glob("[0-9]*/stat"):
                try:
                    fields = status.read_text().rsplit(")", 1)[1].split()
                except OSError:
                    continue
                if int(fields[1]) == parent:
                    child = int(status.parent.name)
                    out.append(child)
                    frontier.append(child)
        return out
    try:
        return [c.pid for c in psutil.Process(pid).children(recursive=True)]
    except psutil.NoSuchProcess:
        return []


def _alive(pids: list[int]) -> list[int]:
    """Those of ``pids`` still running (zombies waiting for init to reap them count as gone)."""
    left = []
    for pid in pids:
        try:
            state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
        except OSError:
            continue
        if state not in ("Z", "X"):
            left.append(pid)
    return left


SIGINT_DEFAULT = "import signal; signal.signal(signal.SIGINT, signal.default_int_handler)\n"
"""First line of a child's ``-c`` script: it takes Ctrl-C even when the test run ignores SIGINT
(a job started with ``&`` from a non-interactive shell does, and the CLI rightly keeps an
inherited "ignore")."""


@pytest.fixture
def sigint_handled():
    """Python's own Ctrl-C handler in this process for the test, whatever the runner inherited."""
    old = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, old)


def _start_generate(tmp_path, *extra, sleep_s=30.0, new_session=False) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO), str(TESTS)]), "MUJOCO_GL": "egl",
           "XIONET_FAKE_SIM_LOG": str(tmp_path / "calls.log")}
    argv = [sys.executable, "-c", SIGINT_DEFAULT + FAKE_CLI, "generate", "--platform", "fake", "--sequences", "4", "--duration", "3",
            "--imu", "ideal", "--out", str(tmp_path / "store"), "--workers", "2", "--option", f"sleep_s={sleep_s}",
            "--no-progress", *extra]
    return subprocess.Popen(argv, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=new_session)


def _wait_for(predicate, timeout: float, what: str):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(0.05)
    raise AssertionError(f"timed out waiting for {what}")


def _workers(pid: int) -> list[int]:
    """Pool workers of ``pid`` (spawned 'multiprocessing.spawn' children, not the resource tracker)."""
    out = []
    for child in _descendants(pid):
        try:
            cmd = Path(f"/proc/{child}/cmdline").read_bytes().replace(b"\0", b" ")
        except OSError:
            continue
        if b"spawn_main" in cmd:
            out.append(child)
    return out


def _kill_all(proc: subprocess.Popen, pids: list[int]) -> None:
    """Test clean-up whatever happened: nothing of ours may outlive the test."""
    for pid in [proc.pid, *pids]:
        try:
            os.kill(pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass
    proc.communicate(timeout=10)


@pytest.mark.slow  # ~10 s on 2 loaded cores: two spawned workers import the package first
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGKILL], ids=["SIGTERM", "SIGKILL"])
def test_signalled_generate_leaves_no_worker_or_resource_tracker(tmp_path, sig):
    """SIGTERM: the parent terminates its pool and exits 143; SIGKILL (no handler can run): the
    workers notice their parent is gone by themselves (PR_SET_PDEATHSIG / getppid)."""
    proc = _start_generate(tmp_path)
    family: list[int] = []
    try:
        _wait_for(lambda: len(_workers(proc.pid)) >= 2, 60, "two workers")
        _wait_for(lambda: (tmp_path / "calls.log").is_file() and len((tmp_path / "calls.log").read_text().split()) >= 2,
                  60, "both workers simulating")
        family = _descendants(proc.pid)
        assert len(family) >= 3  # two workers and the resource tracker
        os.kill(proc.pid, sig)
        _, err = proc.communicate(timeout=15)
        _wait_for(lambda: not _alive(family), 5, f"children {_alive(family)} to exit")
        if sig == signal.SIGTERM:
            assert proc.returncode == 143
            assert err.strip() == "xionet-sim generate: terminated by SIGTERM", err
            assert not (tmp_path / "store").exists()  # a store that got no sequence is not left behind
    finally:
        _kill_all(proc, family)


def test_ctrl_c_during_worker_start_up_prints_no_worker_traceback(tmp_path):
    proc = _start_generate(tmp_path, new_session=True)
    family: list[int] = []
    try:
        _wait_for(lambda: len(_workers(proc.pid)) >= 1, 60, "a worker starting")
        family = _descendants(proc.pid)
        os.killpg(proc.pid, signal.SIGINT)  # what a terminal's Ctrl-C does: the whole process group
        _, err = proc.communicate(timeout=30)
        assert proc.returncode == 130
        assert err.strip() == "xionet-sim generate: interrupted", err
        _wait_for(lambda: not _alive(family), 5, f"children {_alive(family)} to exit")
    finally:
        _kill_all(proc, family)


def test_a_signal_while_workers_start_is_raised_once_they_have_started(sigint_handled):
    """Python runs handlers in the main thread even when another thread took the signal: a
    KeyboardInterrupt in the middle of starting a worker would leave it reading half its
    start-up data (an EOFError traceback from the worker)."""
    import threading

    from xionet_sim import lifecycle

    other = threading.Thread(target=time.sleep, args=(2.0,))
    other.start()
    steps = []
    with pytest.raises(KeyboardInterrupt), lifecycle.supervised(), lifecycle.spawning():
        signal.pthread_kill(other.ident, signal.SIGINT)
        deadline = time.monotonic() + 10
        while lifecycle._Held.signum is None and time.monotonic() < deadline:
            steps.append(1)  # bytecode boundaries: the main thread's handler runs in this loop
        steps.append("started")
    assert steps[-1] == "started" and lifecycle._Held.signum is None
    other.join()


def test_second_ctrl_c_exits_at_once():
    script = (SIGINT_DEFAULT + "import time\nfrom xionet_sim import lifecycle\nwith lifecycle.supervised():\n"
              "    try:\n        print('ready', flush=True); time.sleep(60)\n"
              "    except KeyboardInterrupt:\n        print('cleaning up', flush=True); time.sleep(60)\n")
    proc = subprocess.Popen([sys.executable, "-c", script], env={**os.environ, "PYTHONPATH": str(REPO)},
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "ready"
        proc.send_signal(signal.SIGINT)
        assert proc.stdout.readline().strip() == "cleaning up"
        t0 = time.monotonic()
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=5)
        assert proc.returncode == 130 and time.monotonic() - t0 < 3
    finally:
        proc.kill()
        proc.communicate()


FORKED_WORKER_STUCK_IN_NATIVE_CODE = """
import ctypes, os, signal, sys, time
from xionet_sim import lifecycle

def stuck(_):
    libc = ctypes.CDLL(None)
    mutex = ctypes.create_string_buffer(64)  # zeroed: a default (non-recursive) pthread mutex
    libc.pthread_mutex_lock(mutex)
    print("stuck", flush=True)
    libc.pthread_mutex_lock(mutex)  # relocked: blocks in native code, deaf to Python handlers

with lifecycle.supervised():  # the parent's handlers, which a forked worker inherits
    pool = lifecycle.fork_pool(1)
    pool.apply_async(stuck, (0,))
    time.sleep(2.0)
    t0 = time.monotonic()
    pool.terminate()
    pool.join()
    print("terminated in", round(time.monotonic() - t0, 1), "s", flush=True)
"""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="a glibc pthread mutex stands in for native code")
def test_terminating_a_fork_pool_does_not_wait_for_a_worker_stuck_in_native_code():
    """A forked worker inherits the parent's Python SIGTERM handler, which never runs while the
    worker's main thread is blocked in native code: ``Pool.terminate`` then waited forever (the
    suites' scoring pool hung a ``make demo`` after its last score). ``fork_pool`` workers take
    SIGTERM's default action."""
    proc = subprocess.run([sys.executable, "-c", FORKED_WORKER_STUCK_IN_NATIVE_CODE], check=False,
                          capture_output=True, text=True, timeout=60, env={**os.environ, "PYTHONPATH": str(REPO)})
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.split("\n")
    assert lines[0] == "stuck" and lines[1].startswith("terminated in"), proc.stdout


def test_dataloader_workers_follow_the_same_policy():
    from xionet_sim import lifecycle
    from xionet_sim.train.config import TrainConfig
    from xionet_sim.train.trainer import EpochSampler, _loader

    ds = list(range(8))
    loader = _loader(ds, EpochSampler(8, 0), TrainConfig(num_workers=1, batch_size=4), 0)
    assert loader.worker_init_fn is lifecycle.torch_worker_init
    assert _loader(ds, EpochSampler(8, 0), TrainConfig(batch_size=4), 0).worker_init_fn is None


# ---- 3. quadruped actions ------------------------------------------------------------------

@pytest.mark.parametrize("env_id", ["xionet_sim/Go2-v0", "xionet_sim/Anymal-v0"])
def test_quadruped_envs_reject_nan_and_wrong_shaped_actions(env_id):
    import gymnasium as gym

    import xionet_sim.envs  # noqa: F401 -- registers the environments

    env = gym.make(env_id, imu="ideal").unwrapped
    env.reset(seed=0)
    with pytest.raises(ConfigError, match=r"action: non-finite vx"):
        env.step(np.array([np.nan, 0.0, 0.0]))
    with pytest.raises(ConfigError, match=r"action: non-finite yaw_rate"):
        env.step([0.0, 0.0, np.inf])
    with pytest.raises(ConfigError, match=r"shape \(3,\).*got shape \(2,\)"):
        env.step([0.1, 0.0])
    with pytest.raises(ConfigError, match="3 finite numbers"):
        env.step("fast")
    env.step(np.zeros(3, dtype=np.float32))  # a valid action still works after the refusals
    env.close()


# ---- 4. the CLI error boundary and input checks ---------------------------------------------

def test_permission_error_on_out_is_one_line_naming_the_folder(fake, tmp_path, capsys, monkeypatch):
    import tempfile

    def refuse(*args, dir=None, **kwargs):
        raise PermissionError(13, "Permission denied", str(dir))

    monkeypatch.setattr(tempfile, "mkstemp", refuse)  # as on a read-only --out (the tests may run as root)
    out = tmp_path / "ro"
    assert main(["generate", "--platform", "fake", "--sequences", "1", "--duration", "3", "--out", str(out),
                 "--no-progress"]) == 2
    err = _one_line_error(capsys)
    assert str(out) in err and "Permission denied" in err


def test_os_error_from_an_out_below_a_file_is_one_line(fake, tmp_path, capsys):
    (tmp_path / "file").write_text("x")
    assert main(["generate", "--platform", "fake", "--sequences", "1", "--duration", "3",
                 "--out", str(tmp_path / "file" / "store"), "--no-progress"]) == 2
    assert str(tmp_path / "file") in _one_line_error(capsys)


def test_toml_that_is_not_utf8_names_the_file(tmp_path, capsys):
    cfg = tmp_path / "gen.toml"
    cfg.write_bytes(b'[generate]\nplatform = "go2"\n# \xff\xfe latin-1 comment\n')
    assert main(["generate", "--config", str(cfg), "--out", str(tmp_path / "o")]) == 2
    err = _one_line_error(capsys)
    assert "gen.toml" in err and "UTF-8" in err


ENTRY = (b'{"schema_version": 2, "sequences": [{"name": "a", "file": "%s", "platform": "p", "split": "train", '
         b'"duration_s": 1, "samples": %s, "rate_hz": 200, "has_ground_truth": true, "source": {}}]}')


@pytest.mark.parametrize("content, needle", [
    (b'{"schema_version": 2, "sequences": [], "info": {"x": "\xff"}}', "not UTF-8"),
    (b'[1, 2, 3]', "expected a JSON object, got list"),
    (b'{"schema_version": 2, "sequences": {}}', "field 'sequences' must be a list"),
    (b'{"schema_version": 2, "sequences": [{"name": "a"}]}', "field 'sequences[0].file' missing"),
    (ENTRY % (b"../../etc/passwd", b"3"), "expected a path inside the store"),
    (ENTRY % (b"a.h5", b'"3"'), "field 'sequences[0].samples' must be an integer"),
])
def test_malformed_manifest_is_one_line_naming_file_and_field(tmp_path, capsys, content, needle):
    (tmp_path / "manifest.json").write_bytes(content)
    assert main(["data", "info", str(tmp_path)]) == 2
    err = _one_line_error(capsys)
    assert "manifest.json" in err and needle in err


def test_ronin_info_json_that_is_not_utf8_names_the_file(tmp_path):
    from xionet_sim.data.formats import ronin

    (tmp_path / "info.json").write_bytes(b'{"device": "\xff"}')
    with pytest.raises(DataFormatError, match=r"info.json.*not UTF-8"):
        ronin._load_info(tmp_path / "info.json")


def test_debug_flag_shows_the_traceback(tmp_path, capsys):
    (tmp_path / "manifest.json").write_text("[]")
    assert main(["--debug", "data", "info", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "Traceback" in err and err.strip().splitlines()[-1].startswith("xionet-sim data: error:")


@pytest.mark.parametrize("argv, needle", [
    (["--seed", "-1"], "field 'seed' must be a non-negative integer"),
    (["--sequences", "0"], "field 'sequences' must be an integer >= 1"),
    (["--duration", "0.5"], f"at least {gen.MIN_DURATION_S:g} s"),
])
def test_generate_input_checks(fake, tmp_path, capsys, argv, needle):
    base = ["generate", "--platform", "fake", "--sequences", "1", "--duration", "3", "--out", str(tmp_path / "o"),
            "--no-progress"]
    assert main(base + argv) == 2
    assert needle in _one_line_error(capsys)
    assert not (tmp_path / "o").exists() and fake() == []


def test_generate_refuses_a_non_empty_out_that_is_not_a_store(fake, tmp_path, capsys):
    (tmp_path / "o").mkdir()
    (tmp_path / "o" / "thesis.tex").write_text("precious")
    assert main(["generate", "--platform", "fake", "--sequences", "1", "--duration", "3", "--out", str(tmp_path / "o"),
                 "--overwrite", "--no-progress"]) == 2
    assert "not a dataset store" in _one_line_error(capsys)
    assert sorted(p.name for p in (tmp_path / "o").iterdir()) == ["thesis.tex"]


def test_train_rejects_a_negative_seed(tmp_path, capsys):
    assert main(["train", "--model", "xionet", "--data", str(tmp_path), "--seed", "-3", "--out", str(tmp_path / "r")]) == 2
    assert "field 'seed'" in _one_line_error(capsys)


# ---- 5. train --resume without last.pt --------------------------------------------------------

def test_train_resume_without_last_pt_refuses(tmp_path, capsys):
    run = tmp_path / "mistyped-run"
    assert main(["train", "--model", "xionet", "--data", str(tmp_path), "--out", str(run), "--resume",
                 "--no-progress"]) == 2
    err = _one_line_error(capsys)
    assert "last.pt" in err and "no checkpoint to resume" in err
    assert not run.exists()


# ---- 6. suites validated before any work ----------------------------------------------------

SUITE = '''name = "t"
[[sim]]
name = "ped"
platform = "pedestrian"
sequences = 2
duration = 10.0
imu = "phone"
{extra_sim}
{expert}
[[baselines]]
model = "ronin_resnet"
loss = "mse"
{extra}
'''
EXPERT = '[expert]\nmodel = "xionet"\n'


@pytest.mark.parametrize("parts, needle", [
    ({"expert": ""}, "table [expert] missing"),
    ({"expert": '[expert]\nmodel = "xionett"\n'}, "unknown model 'xionett'"),
    ({"expert": '[expert]\nmodel = "xionet"\npreset = "huge"\n'}, "unknown preset 'huge'"),
    ({"expert": '[expert]\nmodel = "xionet"\nloss = "l7"\n'}, "unknown loss 'l7'"),
    ({"expert": '[expert]\nmodel = "xionet"\noverrides = {colour = 1}\n'}, "takes no argument(s) ['colour']"),
    ({"extra_sim": 'options = {terrain = "lava"}\n'}, "[[sim]] 'ped'"),
    ({"extra": '[[sim]]\nname = "q"\nplatform = "submarine"\n'}, "known platforms"),
    ({"extra": '[[sim]]\nname = "q"\nplatform = "go2"\nimu = "navigation"\n'}, "known presets"),
    ({"extra": '[[sim]]\nname = "q"\nplatform = "go2"\nduration = 0.5\n'}, "at least 2 s"),
    ({"extra": '[[real]]\nname = "r"\nformat = "euroc9"\npath = "x"\n'}, "unknown format 'euroc9'"),
    ({"extra": '[[real]]\nname = "ped"\nformat = "tyrex"\npath = "x"\n'}, "used twice"),
    ({"extra": '[experiments]\nablations = ["no_ekff"]\n'}, "no_ekff"),
    ({"extra": '[training]\nepochs = 0\n'}, "[training]: field 'epochs'"),
    ({"extra": '[ekf]\nupdate_evry = 20\n'}, "update_evry"),
])
def test_suite_is_validated_before_any_work(tmp_path, capsys, parts, needle):
    path = tmp_path / "suite.toml"
    path.write_text(SUITE.format(**{"extra_sim": "", "expert": EXPERT, "extra": "", **parts}))
    out = tmp_path / "run"
    assert main(["bench", str(path), "--out", str(out), "--no-progress"]) == 2
    err = _one_line_error(capsys)
    assert "suite.toml" in err and needle in err
    assert not out.exists()  # nothing generated, nothing trained


def test_programmatic_suite_needs_an_expert():
    from xionet_sim.eval.suite import SimDataset, Suite

    with pytest.raises(BenchmarkError, match=r"\[expert\] missing"):
        Suite(name="x", sim=[SimDataset("a", "go2")])


# ---- 7. one line for a corrupt checkpoint ------------------------------------------------------

def test_corrupt_checkpoint_is_one_line(tmp_path, capsys):
    from xionet_sim.train.checkpoint import read_checkpoint

    run = tmp_path / "run"
    run.mkdir()
    (run / "last.pt").write_bytes(b"PK\x03\x04 this is not a torch file" * 50)
    with pytest.raises(ModelError) as info:
        read_checkpoint(run / "last.pt")
    assert "\n" not in str(info.value) and "not a readable checkpoint" in str(info.value)
    store = DatasetStore(tmp_path / "data", create=True)
    store.add(make_sequence(800, name="tr"), "train")
    store.add(make_sequence(600, seed=1, name="va"), "val")
    assert main(["train", "--model", "xionet", "--data", str(store.root), "--out", str(run), "--resume",
                 "--no-progress"]) == 2
    assert "last.pt: not a readable checkpoint" in _one_line_error(capsys)


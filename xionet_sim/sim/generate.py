"""Dataset generator: many seeded simulator runs into one store, in parallel, resumable.

Every platform's simulator is a function ``simulate_sequence(platform, duration, seed, imu,
options) -> ImuSequence`` (a validated 200 Hz sequence; :class:`SimulationError` on a fall),
found through :data:`SIMULATORS` by a lazy ``"module:function"`` entry point so that importing
this module imports no MuJoCo.

Rules that make a dataset reproducible:

* Seeds. Attempt ``a`` of sequence ``i`` runs with seed
  ``SeedSequence(seed, spawn_key=(i, a)).generate_state(1, uint64) >> 1`` (the same child
  ``SeedSequence(seed).spawn`` would hand out, reached directly), a pure function of
  ``(seed, i, a)``: the bytes of every sequence are the same whatever the worker count, the
  backend or the order in which workers finish.
* Falls. A run that raises :class:`SimulationError` is retried with the next attempt's seed, up
  to ``max_attempts``; each failed attempt (seed and message) is recorded in the sequence's
  ``source["failed_attempts"]``. A sequence whose every attempt fails is left out, listed in
  the manifest under ``info["failed"]``, and the CLI exits non-zero. A fallen episode is never
  kept.
* Splits. Sequence ``i`` goes to the split in which ``frac(i * golden ratio)`` falls on the
  cumulative fractions (0.7/0.15/0.15 by default): deterministic by index, unchanged when a
  dataset grows, and within a sequence or two of the target proportions for any count (a
  low-discrepancy sequence).
* Resuming. The manifest's ``info["generation"]`` records every parameter that affects the
  bytes (platform, duration, IMU preset and its full spec, seed, options, splits, attempts,
  simulator entry point, xionet-sim version) and their fingerprint. A re-run with the same
  parameters skips every sequence already stored with that fingerprint whose file still
  matches the size and sha256 the manifest recorded (a missing, truncated or altered file is
  generated again, and counted as damaged) and may raise the count; different parameters are
  refused unless ``overwrite``. The counters of a run go to ``last_run.json`` beside the
  manifest, never into it: resuming a finished dataset leaves the manifest byte-identical.
  :func:`config_from_store` rebuilds the config from a store, so ``xionet-sim data verify
  --repair`` can regenerate what was damaged.
* Workers follow :mod:`xionet_sim.lifecycle`: they die with the parent, a signal to the
  parent terminates them, and a second Ctrl-C exits at once.
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib
import json
import math
import multiprocessing
import os
import shutil
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from .. import __version__, lifecycle
from ..data.sequence import CANONICAL_RATE_HZ, ImuSequence, validate
from ..data.store import SPLITS, DatasetStore, write_json_atomic
from ..errors import ConfigError, DataFormatError, SimulationError, StoreError
from .imu import ERROR_FREE_PREFIX
from .phones import describe as describe_imu

SIMULATORS: dict[str, str] = {
    "go2": "xionet_sim.sim.quadruped:simulate_sequence",
    "anymal": "xionet_sim.sim.quadruped:simulate_sequence",
    "pedestrian": "xionet_sim.sim.pedestrian:simulate_sequence",
}
"""Platform name -> ``"module:function"`` of its simulator (add more with :func:`register_simulator`)."""

DEFAULT_IMU = {"go2": "mems", "anymal": "tactical", "pedestrian": "phones"}
"""IMU preset used when a config leaves ``imu`` empty: a robot-grade MEMS on the Go2, the
GrandTour CPT7 (HG4930-class) on ANYmal, a phone drawn per person from the ``phones`` fleet
(``sim/phones.py``) on a pedestrian; ``mems`` for other platforms."""

GOLDEN_FRACTION = (math.sqrt(5.0) - 1.0) / 2.0
"""Step of the low-discrepancy sequence that assigns splits by index."""

RATE_TOLERANCE_HZ = 0.5
"""A simulator's output must have a median rate within this of 200 Hz."""

DURATION_TOLERANCE_S = 1.0
"""... and last at least the requested duration minus this."""

MIN_DURATION_S = 2.0
"""Shortest sequence the generator asks for, s: the pedestrian simulator's floor (its plan needs
2 s); the quadruped simulators accept less, but a sequence must hold a 1 s network window."""

LAST_RUN = "last_run.json"
"""File in the store folder with the counters of the latest run (kept out of the manifest, so
that resuming a finished dataset leaves the manifest byte-identical)."""

GENERATION_KEYS = ("platform", "duration", "imu", "imu_spec", "seed", "options", "splits", "max_attempts",
                   "simulator", "name_prefix", "xionet_sim_version")
"""The parameters that must match for a store to be resumed (the sequence count may grow)."""


def register_simulator(name: str, entry_point: str) -> None:
    """Make ``--platform NAME`` run ``entry_point`` (``"package.module:function"``, importable in workers)."""
    if not isinstance(entry_point, str) or entry_point.count(":") != 1:
        raise ConfigError(f"register_simulator: field 'entry_point' must be 'module:function', got {entry_point!r}")
    SIMULATORS[name] = entry_point


def load_simulator(entry_point: str) -> Callable[..., ImuSequence]:
    module_name, _, func_name = entry_point.partition(":")
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise ConfigError(f"simulator entry point {entry_point!r}: module {module_name!r} cannot be imported ({exc})") from None
    func = getattr(module, func_name, None)
    if not callable(func):
        raise ConfigError(f"simulator entry point {entry_point!r}: {module_name} has no function {func_name!r}")
    return func


@dataclass
class GenerateConfig:
    """What to generate (TOML table ``[generate]``, or the ``xionet-sim generate`` flags).

    Attributes:
        platform: a key of :data:`SIMULATORS` ("go2", "anymal", "pedestrian", or a registered one).
        sequences: number of sequences (indices 0 .. sequences-1).
        duration: seconds per sequence.
        imu: IMU preset name, .toml path or phone fleet (``phones``: one phone drawn per
            sequence, ``sim/phones.py``); None picks :data:`DEFAULT_IMU` for the platform.
        seed: dataset seed; each sequence's seed derives from (seed, index, attempt).
        out: store directory.
        workers: parallel simulator processes (1 runs in this process).
        backend: "process" (concurrent.futures, spawn context) or "ray" (optional extra).
        splits: train/val/test fractions (sum 1).
        options: passed to the simulator unchanged (scenario family, terrain, ...).
        max_attempts: runs per sequence before it is recorded as failed.
        name_prefix: sequence names are ``<prefix>_<index:05d>``; None uses the platform.
        overwrite: replace a store made with other parameters instead of refusing.
        ray_address: with backend "ray", the cluster to run on (``ray.init(address=...)``:
            "ray://head:10001", "auto", ...); None uses $RAY_ADDRESS, else starts a local
            instance with ``workers`` CPUs that ends with the call. Not part of the
            dataset's parameters: the bytes are the same wherever the jobs run.
    """

    platform: str = "go2"
    sequences: int = 10
    duration: float = 60.0
    imu: str | None = None
    seed: int = 0
    out: str = "data/generated"
    workers: int = 1
    backend: Literal["process", "ray"] = "process"
    splits: tuple[float, float, float] = (0.7, 0.15, 0.15)
    options: dict[str, Any] = field(default_factory=dict)
    max_attempts: int = 3
    name_prefix: str | None = None
    overwrite: bool = False
    ray_address: str | None = None

    def check(self) -> None:
        where = "generate"
        if self.platform not in SIMULATORS:
            raise ConfigError(f"{where}: field 'platform' is {self.platform!r}; known platforms: {', '.join(sorted(SIMULATORS))}")
        if not isinstance(self.sequences, int) or isinstance(self.sequences, bool) or self.sequences < 1:
            raise ConfigError(f"{where}: field 'sequences' must be an integer >= 1, got {self.sequences!r}")
        if not (isinstance(self.duration, (int, float)) and math.isfinite(self.duration) and self.duration > 0):
            raise ConfigError(f"{where}: field 'duration' must be a positive number of seconds, got {self.duration!r}")
        if self.duration < MIN_DURATION_S:
            raise ConfigError(f"{where}: field 'duration' is {self.duration:g} s; the simulators need at least "
                              f"{MIN_DURATION_S:g} s per sequence")
        if not isinstance(self.seed, int) or isinstance(self.seed, bool) or self.seed < 0:
            raise ConfigError(f"{where}: field 'seed' must be a non-negative integer, got {self.seed!r}")
        if not isinstance(self.workers, int) or self.workers < 1:
            raise ConfigError(f"{where}: field 'workers' must be an integer >= 1, got {self.workers!r}")
        if self.backend not in ("process", "ray"):
            raise ConfigError(f"{where}: field 'backend' must be 'process' or 'ray', got {self.backend!r}")
        if self.ray_address is not None and (not isinstance(self.ray_address, str) or not self.ray_address.strip()):
            raise ConfigError(f"{where}: field 'ray_address' must be a Ray address such as 'ray://head:10001' or 'auto', "
                              f"got {self.ray_address!r}")
        if not isinstance(self.max_attempts, int) or self.max_attempts < 1:
            raise ConfigError(f"{where}: field 'max_attempts' must be an integer >= 1, got {self.max_attempts!r}")
        fr = tuple(float(x) for x in self.splits)
        if len(fr) != len(SPLITS) or min(fr) < 0 or abs(sum(fr) - 1.0) > 1e-9:
            raise ConfigError(f"{where}: field 'splits' must be {len(SPLITS)} non-negative fractions summing to 1 ({'/'.join(SPLITS)}), got {self.splits!r}")
        if not isinstance(self.options, dict):
            raise ConfigError(f"{where}: field 'options' must be a table, got {self.options!r}")
        try:
            json.dumps(self.options, allow_nan=False)
        except (TypeError, ValueError) as exc:
            raise ConfigError(f"{where}: field 'options' must hold plain JSON values ({exc})") from None

    @property
    def imu_name(self) -> str:
        return self.imu or DEFAULT_IMU.get(self.platform, "mems")

    @property
    def prefix(self) -> str:
        return self.name_prefix or self.platform


# ---- pure functions of the parameters ------------------------------------------------------

def sequence_seed(seed: int, index: int, attempt: int = 0) -> int:
    """The simulator seed of attempt ``attempt`` of sequence ``index`` (63-bit, JSON-safe in Python)."""
    state = np.random.SeedSequence(int(seed), spawn_key=(int(index), int(attempt))).generate_state(1, np.uint64)[0]
    return int(state >> np.uint64(1))


def split_of(index: int, fractions: tuple[float, float, float] = (0.7, 0.15, 0.15)) -> str:
    """Split of sequence ``index``: where ``frac(index * golden ratio)`` falls on the cumulative fractions."""
    u = (index * GOLDEN_FRACTION) % 1.0
    edges = np.cumsum(fractions)
    return SPLITS[min(int(np.searchsorted(edges, u, side="right")), len(SPLITS) - 1)]


def sequence_name(prefix: str, index: int) -> str:
    return f"{prefix}_{index:05d}"


def generation_params(config: GenerateConfig) -> dict[str, Any]:
    """The recorded parameters that define the bytes of the dataset (JSON-safe)."""
    spec = describe_imu(config.imu_name)
    return {
        "platform": config.platform,
        "duration": float(config.duration),
        "imu": config.imu_name,
        "imu_spec": spec,
        "seed": int(config.seed),
        "options": json.loads(json.dumps(config.options, sort_keys=True)),
        "splits": [float(x) for x in config.splits],
        "max_attempts": int(config.max_attempts),
        "simulator": SIMULATORS[config.platform],
        "name_prefix": config.prefix,
        "xionet_sim_version": __version__,
    }


def fingerprint(params: dict[str, Any]) -> str:
    blob = json.dumps({k: params[k] for k in GENERATION_KEYS}, sort_keys=True).encode()
    return hashlib.sha256(blob).hexdigest()[:16]


# ---- one sequence (runs in a worker) --------------------------------------------------------

@dataclass(frozen=True)
class Task:
    index: int
    name: str
    platform: str
    entry_point: str
    duration: float
    seed: int
    imu: str
    options: dict
    max_attempts: int


@dataclass
class Outcome:
    index: int
    name: str
    sequence: ImuSequence | None
    seed: int | None
    attempt: int | None
    failed_attempts: list[dict]


def run_task(task: Task) -> Outcome:
    """Run attempts of one sequence until one succeeds.

    SimulationError (a fall) and DataFormatError (output failing validation, e.g. NaN from an
    unstable model) mean "try the next seed"; any other error propagates and stops the run.
    DataFormatError is caught here also because its constructor does not survive pickling.
    """
    simulate = load_simulator(task.entry_point)
    failed: list[dict] = []
    for attempt in range(task.max_attempts):
        seed = sequence_seed(task.seed, task.index, attempt)
        try:
            seq = _check_output(simulate(task.platform, task.duration, seed, task.imu, dict(task.options)), task)
        except (SimulationError, DataFormatError) as exc:  # a fall, or output that fails validation
            failed.append({"attempt": attempt, "seed": seed, "error": str(exc)})
            continue
        return Outcome(task.index, task.name, seq, seed, attempt, failed)
    return Outcome(task.index, task.name, None, None, None, failed)


def _check_output(seq, task: Task) -> ImuSequence:
    """The simulator's sequence renamed and validated, or SimulationError / SequenceError."""
    if not isinstance(seq, ImuSequence):
        raise SimulationError(f"{task.entry_point}: returned {type(seq).__name__}, expected an ImuSequence")
    rate = seq.rate_hz
    if abs(rate - CANONICAL_RATE_HZ) > RATE_TOLERANCE_HZ:
        raise SimulationError(f"{task.entry_point}: sequence {task.name!r} at {rate:.3f} Hz, expected {CANONICAL_RATE_HZ:g} Hz")
    if seq.duration < task.duration - DURATION_TOLERANCE_S:
        raise SimulationError(f"{task.entry_point}: sequence {task.name!r} lasts {seq.duration:.2f} s of the {task.duration:g} s asked")
    return validate(seq.replace(name=task.name), where=f"{task.entry_point} sequence {task.name}")


def error_free_twin(seq: ImuSequence, platform: str, duration: float, imu: str, options: dict | None = None) -> ImuSequence:
    """The generated ``seq`` run again with the same seed and an error-free copy of its IMU.

    Simulators draw motion and sensor errors from independent child generators, so the twin
    has the same motion, sampled at the same rate through the same anti-alias filter, and only
    the sensor's errors are gone: what the filter does on it measures the filter, and the
    difference to ``seq`` measures the IMU error model (the oracle ladder's rung a0).
    """
    src = seq.source
    if src.get("kind") != "simulation" or "seed" not in src:
        raise SimulationError(f"{seq.name}: not a generated sequence (its source records no simulation seed)")
    simulate = load_simulator(str(src.get("simulator") or SIMULATORS[platform]))
    twin = simulate(platform, float(duration), int(src["seed"]), f"{ERROR_FREE_PREFIX}{imu}", dict(options or {}))
    return twin.replace(name=seq.name)


# ---- the dataset ---------------------------------------------------------------------------

def generate(config: GenerateConfig, progress: bool = True) -> DatasetStore:
    """Generate ``config.sequences`` sequences into ``config.out``; skip those already there."""
    params, fp = check_config(config)
    entry = SIMULATORS[config.platform]
    fresh = not DatasetStore.is_store(config.out)
    store = _open_store(Path(config.out), params, fp, config.overwrite)

    names = [sequence_name(config.prefix, i) for i in range(config.sequences)]
    # the manifest is trusted only as far as the files agree with it: a stored sequence whose
    # file is missing, truncated or altered is generated again
    stored = [n for n in names if n in store.entries and store.entries[n].source.get("generation") == fp]
    damaged = {n: problem.detail for n in stored if (problem := store.check(n)) is not None}
    keep = set(stored) - set(damaged)
    todo = [
        Task(i, n, config.platform, entry, float(config.duration), int(config.seed), config.imu_name, dict(config.options), config.max_attempts)
        for i, n in enumerate(names)
        if n not in keep
    ]
    failed = dict(store.info.get("failed", {}))
    for t in todo:
        failed.pop(t.name, None)
    counts = {"generated": 0, "skipped": len(keep), "failed": 0, "damaged": len(damaged)}

    bar = _progress(config, len(todo), counts["skipped"], progress)

    def accept(outcome: Outcome) -> None:
        if outcome.sequence is None:
            failed[outcome.name] = outcome.failed_attempts
            counts["failed"] += 1
            store.set_info(failed=dict(sorted(failed.items())))
        else:
            seq = outcome.sequence
            source = dict(seq.source)
            source.update({
                "kind": "simulation",
                "simulator": entry,
                "generation": fp,
                "dataset_seed": int(config.seed),
                "index": outcome.index,
                "seed": outcome.seed,
                "attempt": outcome.attempt,
                "failed_attempts": outcome.failed_attempts,
            })
            meta = dict(seq.meta)
            meta.setdefault("imu_preset", config.imu_name)
            store.add(seq.replace(source=source, meta=meta), split_of(outcome.index, config.splits))
            counts["generated"] += 1
        if bar is not None:
            bar.update(1)
            bar.set_postfix(failed=counts["failed"])

    try:
        _run(todo, config, accept)
    except BaseException:
        if fresh and len(store) == 0:  # e.g. options only the simulator rejects: leave nothing behind
            _clear_store(store)
            with contextlib.suppress(OSError):
                store.root.rmdir()
        raise
    finally:
        if bar is not None:
            bar.close()
    store.set_info(
        failed=dict(sorted(failed.items())),
        generation={**params, "fingerprint": fp, "sequences": max(config.sequences, int(store.info.get("generation", {}).get("sequences", 0)))},
    )
    write_json_atomic(store.root / LAST_RUN, {"workers": config.workers, "backend": config.backend, **counts,
                                              "damaged_files": damaged, "versions": _versions()})
    return store


def last_run(root: str | Path) -> dict:
    """The counters of the latest :func:`generate` into ``root`` (generated, skipped, failed,
    damaged: stored files that did not match the manifest and were generated again)."""
    path = Path(root) / LAST_RUN
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        return {}
    except (OSError, ValueError) as exc:
        raise StoreError(f"{path}: unreadable run record ({exc})") from None
    return data if isinstance(data, dict) else {}


def check_config(config: GenerateConfig) -> tuple[dict[str, Any], str]:
    """Every check that needs no simulation (fields, IMU preset, simulator, its options);
    returns the generation parameters and their fingerprint."""
    config.check()
    params = generation_params(config)
    entry = SIMULATORS[config.platform]
    load_simulator(entry)  # fail fast, in this process, on a missing simulator
    checker = getattr(importlib.import_module(entry.partition(":")[0]), "check_options", None)
    if callable(checker):
        checker(config.platform, dict(config.options))
    return params, fingerprint(params)


def config_from_store(store: DatasetStore) -> GenerateConfig:
    """The :class:`GenerateConfig` that made ``store`` (from ``info["generation"]``), for
    regenerating damaged or missing sequences. StoreError when the store was not generated or
    its parameters cannot be run here (another simulator registered, another version)."""
    where = f"{store.root}/manifest.json"
    g = store.info.get("generation")
    if not isinstance(g, dict):
        raise StoreError(f"{where}: field 'info.generation' missing: not made by 'xionet-sim generate'")
    missing = [k for k in (*GENERATION_KEYS, "sequences", "fingerprint") if k not in g]
    if missing:
        raise StoreError(f"{where}: field 'info.generation' lacks {', '.join(missing)}")
    if SIMULATORS.get(g["platform"]) != g["simulator"]:
        raise StoreError(f"{where}: field 'info.generation.simulator' is {g['simulator']!r}; platform "
                         f"{g['platform']!r} runs {SIMULATORS.get(g['platform'])!r} here")
    try:
        config = GenerateConfig(platform=g["platform"], sequences=int(g["sequences"]), duration=float(g["duration"]),
                                imu=g["imu"], seed=int(g["seed"]), out=str(store.root), splits=tuple(g["splits"]),
                                options=dict(g["options"]), max_attempts=int(g["max_attempts"]),
                                name_prefix=g["name_prefix"])
        _, fp = check_config(config)
    except (TypeError, ValueError, ConfigError) as exc:
        raise StoreError(f"{where}: field 'info.generation' cannot be run here ({exc})") from None
    if fp != g["fingerprint"]:
        diffs = [k for k in GENERATION_KEYS if generation_params(config).get(k) != g.get(k)]
        raise StoreError(f"{where}: field 'info.generation' differs from what this xionet-sim would run "
                         f"({', '.join(diffs) or 'fingerprint'})")
    return config


def _open_store(root: Path, params: dict, fp: str, overwrite: bool) -> DatasetStore:
    if not DatasetStore.is_store(root) and root.exists() and (not root.is_dir() or any(root.iterdir())):
        raise StoreError(f"{root}: exists and is not a dataset store (no manifest.json); choose a new or empty --out")
    if DatasetStore.is_store(root):
        store = DatasetStore(root)
        old = store.info.get("generation")
        if old is None and len(store) and not overwrite:
            raise StoreError(f"{root}: holds {len(store)} sequence(s) not made by 'xionet-sim generate'; choose another --out or pass --overwrite")
        if old is not None and old.get("fingerprint") != fp and not overwrite:
            diffs = [k for k in GENERATION_KEYS if old.get(k) != params.get(k)]
            shown = "; ".join(f"field '{k}' is {_short(old.get(k))} there, {_short(params.get(k))} here" for k in diffs[:4])
            raise StoreError(f"{root}/manifest.json: generated with different parameters ({shown}); pass --overwrite to replace it")
        if overwrite and (old is None or old.get("fingerprint") != fp):
            _clear_store(store)
        else:
            return store
    store = DatasetStore(root, create=True, info={"generation": {**params, "fingerprint": fp, "sequences": 0}, "failed": {}})
    return store


def _clear_store(store: DatasetStore) -> None:
    """Delete the files a store's manifest names, then the manifest (nothing else in the folder)."""
    for entry in store.entries.values():
        (store.root / entry.file).unlink(missing_ok=True)
    (store.root / "manifest.json").unlink()
    (store.root / LAST_RUN).unlink(missing_ok=True)
    seq_dir = store.root / "sequences"
    if seq_dir.is_dir() and not any(seq_dir.iterdir()):
        shutil.rmtree(seq_dir)


def _short(value: Any) -> str:
    text = json.dumps(value, sort_keys=True)
    return text if len(text) <= 60 else text[:57] + "..."


def _versions() -> dict[str, str]:
    out = {"xionet_sim": __version__, "numpy": np.__version__}
    for mod in ("scipy", "mujoco", "h5py"):
        try:
            out[mod] = importlib.import_module(mod).__version__
        except ImportError:
            pass
    return out


def _progress(config: GenerateConfig, total: int, skipped: int, enabled: bool):
    if not enabled:
        return None
    from tqdm import tqdm

    return tqdm(total=total + skipped, initial=skipped, desc=f"generate {config.platform}", unit="seq")


def _run(tasks: list[Task], config: GenerateConfig, accept: Callable[[Outcome], None]) -> None:
    if not tasks:
        return
    if config.backend == "ray":
        _run_ray(tasks, config.workers, accept, config.ray_address)
    elif config.workers == 1:
        for task in tasks:
            accept(run_task(task))
    else:
        _run_processes(tasks, config.workers, accept)


def _run_processes(tasks: list[Task], workers: int, accept: Callable[[Outcome], None]) -> None:
    """A spawn-context pool (fork is unsafe once MuJoCo or OpenGL state exists); at most 2x workers in flight.

    Lifecycle (:mod:`xionet_sim.lifecycle`): workers are started with SIGINT blocked and ignore
    it, die with this process, and are terminated (not waited for) when anything, a signal
    included, stops the loop; a second signal during that exits at once.
    """
    ctx = multiprocessing.get_context("spawn")
    queue = list(reversed(tasks))
    pool = ProcessPoolExecutor(max_workers=min(workers, len(tasks)), mp_context=ctx,
                               initializer=lifecycle.worker_init, initargs=(os.getpid(),))
    pending: set = set()
    with lifecycle.supervised(kill=lambda: lifecycle.kill_pool(pool)):
        try:
            while queue or pending:
                while queue and len(pending) < 2 * workers:
                    with lifecycle.spawning():  # submit may start a worker process
                        pending.add(pool.submit(run_task, queue.pop()))
                done, pending = wait(pending, return_when=FIRST_COMPLETED)
                for fut in done:
                    accept(fut.result())
        except BaseException:
            lifecycle.stop_pool(pool)
            raise
        pool.shutdown(wait=True)


def _run_ray(tasks: list[Task], workers: int, accept: Callable[[Outcome], None], address: str | None = None) -> None:
    """One Ray task per sequence. ``address`` (else $RAY_ADDRESS) connects to a running cluster,
    whose workers must have this xionet-sim installed (docs/scaling.md); without one, a local
    instance limited to ``workers`` CPUs is started and shut down when the call ends."""
    try:
        import ray
    except ModuleNotFoundError:
        raise ConfigError("generate: field 'backend' is 'ray' but ray is not installed; install the optional extra: pip install 'xionet-sim[ray]'") from None
    address = address or os.environ.get("RAY_ADDRESS") or None
    started_here = not ray.is_initialized()
    if started_here and address:
        try:
            ray.init(address=address, log_to_driver=False)
        except (ConnectionError, ValueError, RuntimeError) as exc:
            raise ConfigError(f"generate: field 'ray_address' is {address!r}: cannot connect to a Ray cluster there ({exc})") from None
    elif started_here:  # "local": a new instance even where `ray start` left a cluster on this machine
        ray.init(address="local", num_cpus=workers, include_dashboard=False, log_to_driver=False)
    try:
        remote = ray.remote(num_cpus=1)(_ray_task)
        pending = [remote.remote(t) for t in tasks]
        here = _versions()
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            outcome, there = ray.get(done[0])
            check_worker_versions(here, there)
            accept(outcome)
    finally:
        # the lifecycle policy for Ray: a local instance this call started (and its workers)
        # ends with the call, also on Ctrl-C or SIGTERM; a cluster the caller connected to stays
        if started_here:
            ray.shutdown()


def _ray_task(task: Task) -> tuple[Outcome, dict[str, str]]:
    """:func:`run_task` on a Ray worker, with the worker's versions of what decides the bytes."""
    return run_task(task), _versions()


def check_worker_versions(here: dict[str, str], there: dict[str, str]) -> None:
    """ConfigError when a worker runs another xionet-sim, numpy, scipy, mujoco or h5py than
    this process: its sequences could differ from the ones recorded under this fingerprint."""
    diffs = [f"{k} {there.get(k, 'missing')} there, {v} here" for k, v in here.items() if there.get(k) != v]
    if diffs:
        raise ConfigError(f"generate: field 'ray_address': a Ray worker runs other versions ({'; '.join(diffs)}); "
                          "install the same ones on every node (docs/scaling.md)")

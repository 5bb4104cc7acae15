"""The benchmark harness: data -> training -> EKF pipeline -> metrics, cached by content.

:func:`run_suite` composes the layers below it and nothing else: the generator and readers make
stores, the trainer makes checkpoints, :mod:`.pipeline` runs models through the EKF,
:mod:`.metrics` scores, :mod:`.report` writes. Every stage is keyed by the hash of what
determines it (:mod:`.cache`), so re-running a suite only redoes stages whose inputs changed.
"""

from __future__ import annotations

import dataclasses
import json
import os
import platform as _platform
import re
import subprocess
import time
from collections.abc import Callable
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from .. import __version__, frames, lifecycle
from ..config import from_dict, to_dict
from ..data.store import DatasetStore
from ..errors import BenchmarkError, XIONetSimError
from ..filter.ekf import EkfConfig
from ..filter.runner import warm_kernels
from ..models.classifier import Router
from . import metrics
from .cache import StageCache, content_key, source_fingerprint
from .pipeline import (
    TrajectoryResult,
    ekf_config_for,
    integrate_displacements,
    network_only_windows,
    predict_displacements,
    run_ekf,
    run_ekf_many,
    run_network_only,
    run_oracle,
    standing_still,
    window_errors,
)
from .report import (
    LADDER,
    NETWORK_ONLY_GROUP,
    REFERENCE_GROUP,
    RUNG_A,
    RUNG_A0,
    RUNG_A1,
    STANDING_STILL,
    network_only_title,
)
from .suite import ModelSpec, Suite

QUADRUPED_ROBOTS = ("go2", "anymal")


def platform_of(sim_platform: str) -> str:
    """Platform label (the classifier's classes) of a simulator name."""
    return "quadruped" if sim_platform in QUADRUPED_ROBOTS else sim_platform




STAGE_SOURCES = {
    "sim": ("sim", "assets", "data", "frames.py"),
    "real": ("data", "frames.py"),
    "train": ("models", "train", "data"),
    "eval": ("filter", "eval/pipeline.py", "eval/metrics.py", "eval/online.py", "models", "data/windows.py"),
}
"""The package sources each kind of stage depends on: their hash is part of its cache key."""


@dataclass
class DataRef:
    """A store made for the suite, with its cache key and role."""

    name: str
    path: Path
    key: str
    platform: str | None
    role: str  # "sim" | "real-test" | "real-train"


@dataclass
class TrainedModel:
    label: str
    key: str
    checkpoint: Path
    model: torch.nn.Module
    fixed_cov: np.ndarray | None
    seconds: float
    history: list = field(default_factory=list)
    threads: int | None = None  # intra-op threads it trained with (None: not recorded, an older cache)
    chosen_epoch: int | None = None  # the epoch best.pt holds (its checkpoint's own record)


@dataclass
class TrainJob:
    """One model the suite trains: its label, what it is and the stores it learns from."""

    label: str
    spec: ModelSpec
    refs: list[DataRef]
    task: str = "regressor"
    platforms: list[str] | None = None
    init_from: str | None = None
    """Label of a job of an earlier :meth:`Harness.train_all` call whose checkpoint starts this
    one (fine-tuning); None: random initialisation."""
    lr_factor: float = 1.0
    """This job's learning rate as a factor of the suite's (fine-tuning's smaller steps)."""


@dataclass
class EvalTask:
    """One method scored on one test sequence; ``runner(seq) -> (TrajectoryResult, extra)``.
    A runner with a ``many(seqs)`` attribute scores several sequences at once; ``batch`` names
    the tasks scored together with this one (part of its cache key: the networks' batch changes
    their float rounding)."""

    method: str
    key_parts: list
    ref: DataRef
    name: str
    runner: object
    group: str
    batch: tuple = ()


LOCKSTEP_SEQUENCES = 8
"""Test sequences of one method scored together (their network windows batched): fixed, not
derived from the worker count, so that the numbers do not depend on it."""


def lockstep_batches(tasks: list[EvalTask]) -> list[list[int]]:
    """Task indices in scoring units: consecutive tasks of one method whose runner scores many
    at once, in groups of at most :data:`LOCKSTEP_SEQUENCES`; every other task alone. Sets each
    grouped task's ``batch``."""
    units: list[list[int]] = []
    open_unit: dict[int, list[int]] = {}  # id(runner) -> the unit being filled
    for k, task in enumerate(tasks):
        if getattr(task.runner, "many", None) is None:
            units.append([k])
            continue
        unit = open_unit.get(id(task.runner))
        if unit is None or len(unit) == LOCKSTEP_SEQUENCES:
            unit = open_unit[id(task.runner)] = []
            units.append(unit)
        unit.append(k)
    for unit in units:
        if len(unit) > 1:
            members = tuple(f"{tasks[k].ref.name}/{tasks[k].name}" for k in unit)
            for k in unit:
                tasks[k].batch = members
    return units


_FORKED: tuple | None = None
"""(harness, tasks) that forked scoring workers inherit (closures cannot be pickled)."""


def _outcomes_forked(unit: list[int]) -> list[tuple]:
    h, tasks = _FORKED
    return h.outcomes([tasks[k] for k in unit])


class SourceFactory:
    """A fresh EKF measurement source per sequence over one set of networks (a classifier
    routing to experts, or one model): an ``eval.online.RoutedModels`` over models made once
    per process (scoring workers are forked), on first use, with ``inference``:

    * ``torch``: ``eval.online.TorchModels``, the operations of :class:`.pipeline.RoutedSource`
      and :class:`.pipeline.ModelSource` (the same results to the bit);
    * ``onnx``: ``eval.online.OnnxModels`` (batch-1 graphs exported in memory, dynamic-batch
      ones for lockstep batches), the same routing and covariances within float tolerance
      (tests/test_online.py) at a fraction of torch's per-call cost for these small networks.

    Sources from one factory share their models, so :func:`.pipeline.run_ekf_many` batches
    their windows.
    """

    def __init__(self, inference: str, platforms: list[str], experts: dict, classifier=None, fixed_covs=None,
                 threads: int = 1):
        from .online import RunModels

        self.inference, self.threads = inference, threads
        self.run = RunModels(list(platforms), experts, classifier, dict(fixed_covs or {}), "benchmark")
        self._models: dict[int, object] = {}  # pid -> TorchModels | OnnxModels
        self._graphs = None  # the ONNX graphs, exported once in this process, before workers fork

    def prepare(self) -> None:
        """Export the ONNX graphs now (the harness calls it before forking its scoring workers,
        which then inherit them instead of exporting their own)."""
        if self.inference == "onnx":
            self.graphs()

    def graphs(self):
        """Batch-1 and dynamic-batch ONNX graphs of the networks (``eval.online.export_graphs``),
        exported on first use."""
        from .online import export_graphs

        if self._graphs is None:
            self._graphs = export_graphs(self.run)
        return self._graphs

    def __call__(self):
        from .online import OnnxModels, RoutedModels, TorchModels

        models = self._models.get(os.getpid())
        if models is None:
            models = OnnxModels.from_graphs(self.run, self.graphs(), self.threads) if self.inference == "onnx" \
                else TorchModels(self.run)
            self._models[os.getpid()] = models
        return RoutedModels(models, self.run.platforms, self.run.fixed_covs)


def train_stage(cfg, d: Path, data: list[str], task: str, threads: int, progress: bool = False) -> dict:
    """Train ``cfg`` into ``d`` and return the stage's metadata (checkpoint, seconds, the fixed
    covariance a model without a covariance head is scored with, history, threads). Module-level
    so that a worker process can run it; the runtime is pinned to ``threads`` while it trains."""
    from ..train.checkpoint import load_checkpoint
    from ..train.trainer import train

    with pinned_runtime(threads):
        t0 = time.perf_counter()
        result = train(cfg, d, resume=(d / "last.pt").is_file(), progress=progress)
        # a resumed training ran only its last epochs here: its epochs' own times are the cost
        epochs_s = sum(float(h.get("time_s") or 0.0) for h in getattr(result, "history", []) if isinstance(h, dict))
        seconds = max(time.perf_counter() - t0, epochs_s)
        fixed = None
        model, _ = load_checkpoint(result.checkpoint, "cpu")
        if task == "regressor" and "cov" not in _probe(model):
            fixed = _calibrate(model, [Path(x) for x in data])
    return {"checkpoint": str(Path(result.checkpoint).relative_to(d)), "seconds": seconds,
            "fixed_cov": None if fixed is None else fixed.tolist(),
            "history": _jsonable(getattr(result, "history", [])), "threads": threads}


def _training_cost(cfg) -> float:
    """Relative cost of a training: FLOPs per window times windows drawn (for ordering only)."""
    from ..models import registry
    from ..models.flops import flops_per_window

    model = registry.build(cfg.model, cfg.preset, **cfg.overrides)
    return float(flops_per_window(model)) * cfg.epochs * max(1, cfg.max_windows_per_epoch)


@torch.no_grad()
def _probe(model) -> dict:
    model.eval()
    return model(torch.zeros(2, 6, 200))


@torch.no_grad()
def _calibrate(model, paths: list[Path]) -> np.ndarray:
    """Fixed covariance for a model without an uncertainty head: residuals on validation."""
    from ..data.dataset import WindowDataset
    from ..data.windows import WindowSpec
    from ..models.baselines.calibration import calibrate_fixed_covariance

    preds, targets = [], []
    split = "val" if any(DatasetStore(p).names(split="val") for p in paths) else "train"
    for path in paths:
        if not DatasetStore(path).names(split=split):
            continue  # e.g. a test-only set beside the training set
        ds = WindowDataset(path, split=split, spec=WindowSpec(stride=50))
        loader = torch.utils.data.DataLoader(ds, batch_size=256)
        for batch in loader:
            preds.append(model(batch["x"])["disp"].numpy())
            targets.append(batch["y"].numpy())
    if not preds:
        raise BenchmarkError("no validation windows to calibrate a fixed covariance on")
    return np.asarray(calibrate_fixed_covariance(np.concatenate(preds), np.concatenate(targets)), dtype=float)


class Harness:
    """Runs one suite into ``out``; ``log`` receives one-line progress messages."""

    def __init__(self, suite: Suite, out: str | Path, log=print, progress: bool = True):
        self.suite = suite
        self.out = Path(out)
        self.cache = StageCache(self.out / "cache")
        self.log = log
        self.progress = progress
        self.timings: dict[str, float] = {}
        self.notes: list[str] = []
        self.ekf_config = from_dict(EkfConfig, dict(suite.ekf), f"suite {suite.name}: [ekf]")
        self.data: list[DataRef] = []
        self.models: dict[str, TrainedModel] = {}
        self.stage_threads = max(1, torch.get_num_threads() // suite.workers)
        """Intra-op threads of every training and every scoring (the run's, shared among the
        suite's workers); part of those stages' cache keys, since the thread count changes
        the order of floating-point sums."""

    # ---------------------------------------------------------------- data
    def prepare_data(self) -> None:
        from ..sim.generate import GenerateConfig, generate

        t0 = time.perf_counter()
        for ds in self.suite.sim:
            key = content_key("sim", dataclasses.asdict(ds), source_fingerprint(*STAGE_SOURCES["sim"]))
            d = self.cache.dir("data", key)
            if self.cache.done("data", key) is None:
                self.log(f"[data] generating {ds.name}: {ds.sequences} x {ds.duration:.0f} s {ds.platform} ({ds.imu} IMU)")
                cfg = GenerateConfig(platform=ds.platform, sequences=ds.sequences, duration=ds.duration, imu=ds.imu,
                                     seed=ds.seed, out=str(d), workers=max(1, min(2, os.cpu_count() or 1)),
                                     options=dict(ds.options), splits=tuple(ds.splits))
                generate(cfg, progress=self.progress)
                self.cache.finish("data", key, {"dataset": dataclasses.asdict(ds)})
            self.data.append(DataRef(ds.name, d, key, platform_of(ds.platform), "sim"))
        for rd in self.suite.real:
            path = rd.resolve()
            if path is None:
                self.notes.append(f"real dataset '{rd.name}' skipped: {rd.path} not found")
                self.log(f"[data] {rd.name}: skipped ({rd.path} not found)")
                continue
            key = content_key("real", dataclasses.asdict(rd), str(path), source_fingerprint(*STAGE_SOURCES["real"]))
            d = self.cache.dir("data", key)
            if self.cache.done("data", key) is None:
                self.log(f"[data] reading {rd.name} ({rd.format}) from {path}")
                self._convert_real(rd.format, path, self.cache.fresh("data", key), rd.role)
                self.cache.finish("data", key, {"dataset": dataclasses.asdict(rd), "path": str(path)})
            role = "real-train" if rd.role == "train" else "real-test"
            self.data.append(DataRef(rd.name, d, key, None, role))
        self.timings["data_s"] = time.perf_counter() - t0

    def _convert_real(self, fmt: str, src: Path, dst: Path, role: str) -> None:
        """The library's convert, with the harness's split: a test set is all test; a training
        set is split 2/3 train, 1/3 val by the name hash (stable whatever else is in the folder)."""
        from ..data.convert import FixedSplit, HashSplit, convert

        split = FixedSplit("test") if role != "train" else HashSplit(train_below=67, val_below=100, honour_declared=False)
        report = convert(fmt, src, dst, split=split, require_ground_truth=True, progress=False,
                         info={"format": fmt, "source": str(src)})
        for s in report.skipped:
            self.notes.append(f"{src}: skipped ({s.kind}) {s.path}: {s.reason}")
        self.log(f"[data] {src}: {report.written} sequence(s), {len(report.failed)} failed, "
                 f"{len(report.skipped) - len(report.failed)} not recordings, {report.without_ground_truth} without ground truth")

    def ekf_for(self, seq) -> EkfConfig:
        """The filter settings for ``seq``: derived from its IMU, then the suite's ``[ekf]``."""
        return ekf_config_for(seq, self.suite.ekf, f"suite {self.suite.name}: [ekf]")

    def stores(self, platform: str | None = None, roles=("sim",)) -> list[DataRef]:
        out = []
        for ref in self.data:
            if ref.role not in roles:
                continue
            if platform is not None and ref.platform not in (platform, None):
                continue
            out.append(ref)
        return out

    # ---------------------------------------------------------------- training
    def plan(self, job: TrainJob) -> tuple:
        """The trainer config of ``job``, its cache key and its stage folder."""
        from ..train.config import TrainConfig

        if not job.refs:
            raise BenchmarkError(f"suite {self.suite.name}: no training data for {job.label}")
        budget = self.suite.training
        has_val = any(DatasetStore(r.path).names(split="val") for r in job.refs)
        parent = None
        if job.init_from is not None:
            parent = self.models.get(job.init_from)
            if parent is None:
                raise BenchmarkError(f"suite {self.suite.name}: {job.label} starts from {job.init_from}, which is not "
                                     "trained yet (train it in an earlier train_all call)")
        cfg = TrainConfig(
            val_split="val" if has_val else "",
            model=job.spec.model,
            preset=job.spec.preset,
            overrides=dict(job.spec.overrides),
            task=job.task,
            data=tuple(str(r.path) for r in job.refs),
            platforms=tuple(job.platforms or ()),
            loss="auto" if job.task == "classifier" else job.spec.loss,
            loss_params=dict(job.spec.loss_params),
            seed=self.suite.seed,
            init_from="" if parent is None else str(parent.checkpoint),
            **(budget.train_kwargs(job.task, job.spec.loss) | {"lr": budget.lr * job.lr_factor}),
        )
        # stores and the parent by content key, not by path: the key must not depend on --out
        key = content_key("train", to_dict(cfg) | {"data": [r.key for r in job.refs], "threads": self.stage_threads,
                                                   "init_from": None if parent is None else parent.key},
                          source_fingerprint(*STAGE_SOURCES["train"]))
        return cfg, key, self.cache.dir("train", key)

    def train_all(self, jobs: list[TrainJob], workers: int = 1) -> dict[str, TrainedModel]:
        """Train every job (cached ones are loaded), ``workers`` at a time in separate processes.

        Jobs are independent and every training pins :attr:`stage_threads` whether it runs in a
        worker or here, so the worker count changes only the wall time, not the weights.
        ``workers`` = 1 trains in this process."""
        plans = [(job, *self.plan(job)) for job in jobs]
        pending: dict[str, tuple] = {}  # key -> (job, cfg, d): what this run trains
        for job, cfg, key, d in plans:
            if key not in pending and self.cache.done("train", key) is None:
                pending[key] = (job, cfg, d)
        if workers > 1 and len(pending) > 1:
            self._train_in_workers(pending, workers)
        return {job.label: self.train(job, cfg, key, d, quiet=key in pending) for job, cfg, key, d in plans}

    def _train_in_workers(self, pending: dict[str, tuple], workers: int) -> None:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor, as_completed

        ctx = multiprocessing.get_context("spawn")  # a forked torch/OpenMP runtime can hang
        with ProcessPoolExecutor(max_workers=min(workers, len(pending)), mp_context=ctx) as pool:
            futures = {}
            # longest first: packs best
            for key, (job, cfg, d) in sorted(pending.items(), key=lambda item: -_training_cost(item[1][1])):
                self.log(f"[train] {job.label}: {job.spec.model}/{job.spec.preset} on "
                         f"{', '.join(r.name for r in job.refs)} (worker, {self.stage_threads} thread(s))")
                futures[pool.submit(train_stage, cfg, d, [str(r.path) for r in job.refs], job.task,
                                    self.stage_threads)] = (job, key)
            try:
                for fut in as_completed(futures):  # each recorded as it finishes
                    job, key = futures[fut]
                    try:
                        meta = fut.result()
                    except XIONetSimError:
                        raise
                    except Exception as exc:
                        raise BenchmarkError(f"suite {self.suite.name}: training {job.label} failed in a worker: "
                                             f"{type(exc).__name__}: {exc}") from exc
                    self.cache.finish("train", key, {"label": job.label, **meta})
                    self.log(f"[train] {job.label}: done in {meta['seconds']:.0f} s")
            except BaseException:
                for fut in futures:  # a failure (or Ctrl-C) stops what has not started
                    fut.cancel()
                raise

    def train(self, job: TrainJob, cfg, key: str, d: Path, quiet: bool = False) -> TrainedModel:
        """Train one planned job here unless the cache has it, then load it; ``quiet``: do not
        log "cached" for a job this run has just trained (in a worker)."""
        from ..train.checkpoint import load_checkpoint

        label = job.label
        if not cfg.val_split:
            self.notes.append(f"{label}: no validation sequences; trained without validation (fixed epochs)")
        done = self.cache.done("train", key)
        if done is None:
            self.log(f"[train] {label}: {job.spec.model}/{job.spec.preset} on {', '.join(r.name for r in job.refs)}")
            meta = train_stage(cfg, d, [str(r.path) for r in job.refs], job.task, self.stage_threads,
                               progress=self.progress)
            done = self.cache.finish("train", key, {"label": label, **meta})
        elif not quiet:
            self.log(f"[train] {label}: cached")
        model, meta = load_checkpoint(d / done["checkpoint"], "cpu")
        model.eval()
        fixed = None if done["fixed_cov"] is None else np.asarray(done["fixed_cov"])
        tm = TrainedModel(label, key, d / done["checkpoint"], model, fixed, done["seconds"], done.get("history", []),
                          done.get("threads"), meta.get("epoch"))
        self.models[label] = tm
        return tm

    # ---------------------------------------------------------------- evaluation
    def test_sequences(self) -> list[tuple[DataRef, str]]:
        out = []
        cap = self.suite.experiments.max_test_sequences
        for ref in self.data:
            if ref.role == "real-train":
                continue
            names = DatasetStore(ref.path).names(split="test")
            out.extend((ref, n) for n in (names[:cap] if cap else names))
        return out

    def eval_key(self, method: str, key_parts: list, ref: DataRef, name: str, batch: tuple = ()) -> str:
        parts = [method, key_parts, ref.key, name, to_dict(self.ekf_config), self.suite.rte_window_s,
                 self.stage_threads, self.suite.experiments.inference, source_fingerprint(*STAGE_SOURCES["eval"])]
        return content_key("eval", *parts, *([{"lockstep": list(batch)}] if batch else []))

    def evaluate_all(self, tasks: list[EvalTask], workers: int = 1):
        """``(task, outcome)`` for every task in order, ``outcome`` as :meth:`outcome` gives it.
        Tasks are scored in the units of :func:`lockstep_batches`; units with a task not in the
        cache are scored ``workers`` at a time in forked processes (each pinned to
        :attr:`stage_threads`, as the scoring in this process is)."""
        units = lockstep_batches(tasks)
        pending = [u for u in units if any(
            self.cache.done("eval", self.eval_key(tasks[k].method, tasks[k].key_parts, tasks[k].ref, tasks[k].name,
                                                  tasks[k].batch)) is None for k in u)]
        unit_of = {k: unit for unit in units for k in unit}
        if pending:  # what every worker would otherwise load (or compile) for itself
            warm_kernels()
        for prepare in {id(p): p for u in pending if (p := getattr(tasks[u[0]].runner, "prepare", None))}.values():
            prepare()
        if workers <= 1 or len(pending) <= 1:
            yield from self._in_order(tasks, unit_of, iter(()), set())
            return
        global _FORKED
        _FORKED = (self, tasks)
        try:
            # fork, not spawn: the runners are closures over the trained models; the children
            # only read them and write their own cache folders
            with lifecycle.fork_pool(min(workers, len(pending))) as pool:
                scored = pool.imap(_outcomes_forked, pending)  # in the order of ``pending``
                yield from self._in_order(tasks, unit_of, scored, {id(u) for u in pending})
        finally:
            _FORKED = None

    def _in_order(self, tasks, unit_of, scored, waiting: set):
        """Yield ``(task, outcome)`` in task order: a unit's outcomes from ``scored`` (the
        workers' answers, in unit order) when it is ``waiting``, else scored here (cached)."""
        results: dict[int, tuple] = {}
        for k, task in enumerate(tasks):
            if k not in results:
                unit = unit_of[k]
                outs = next(scored) if id(unit) in waiting else self.outcomes([tasks[j] for j in unit])
                results.update(zip(unit, outs))
            yield task, results.pop(k)

    def outcome(self, task: EvalTask) -> tuple[str, object]:
        """``("row", row)`` or ``("note", why)``: one task scored (cached), a per-sequence failure
        turned into a note; a diagnostic rung (group ``ladder``) that cannot run on one sequence
        must not cost the suite."""
        try:
            with pinned_runtime(self.stage_threads):
                return "row", self.evaluate(task)
        except XIONetSimError as exc:
            return "note", f"{task.method} on {task.ref.name}/{task.name}: {exc}"
        except (ValueError, FloatingPointError, np.linalg.LinAlgError) as exc:
            if task.group != "ladder":
                raise
            return "note", f"{task.method} on {task.ref.name}/{task.name}: not scored ({type(exc).__name__}: {exc})"

    def outcomes(self, unit: list[EvalTask]) -> list[tuple[str, object]]:
        """:meth:`outcome` of every task of a unit; a lockstep unit scores its sequences together
        (``runner.many``), and if that fails, each alone, so that one bad sequence only costs
        itself."""
        if len(unit) == 1:
            return [self.outcome(unit[0])]
        keys = [self.eval_key(t.method, t.key_parts, t.ref, t.name, t.batch) for t in unit]
        done = [self.cache.done("eval", key) for key in keys]
        if all(d is not None for d in done):
            return [("row", d) for d in done]
        try:
            with pinned_runtime(self.stage_threads):
                seqs = [DatasetStore(t.ref.path).load(t.name) for t in unit]
                t0 = time.perf_counter()
                scored = unit[0].runner.many(seqs)
                seconds = time.perf_counter() - t0
                samples = sum(len(s.t) for s in seqs)
                return [("row", d if d is not None else
                         self._record(t, key, seq, traj, extra, seconds * len(seq.t) / samples))
                        for t, key, d, seq, (traj, extra) in zip(unit, keys, done, seqs, scored)]
        except (XIONetSimError, ValueError, FloatingPointError, np.linalg.LinAlgError):
            return [self.outcome(t) for t in unit]

    def evaluate(self, task: EvalTask) -> dict:
        """Score one method on one sequence (cached) with ``task.runner(seq)``."""
        key = self.eval_key(task.method, task.key_parts, task.ref, task.name, task.batch)
        done = self.cache.done("eval", key)
        if done is not None:
            return done
        seq = DatasetStore(task.ref.path).load(task.name)
        t0 = time.perf_counter()
        traj, extra = task.runner(seq)
        return self._record(task, key, seq, traj, extra, time.perf_counter() - t0)

    def _record(self, task: EvalTask, key: str, seq, traj: TrajectoryResult, extra: dict, seconds: float) -> dict:
        """The cached row of one scored sequence (``seconds``: its scoring time; in a lockstep
        unit, the unit's time shared by sample count)."""
        d = self.cache.fresh("eval", key)
        row = {"method": task.method, "dataset": task.ref.name, "sequence": task.name, "platform": seq.platform,
               "seconds": seconds, "duration_s": float(seq.t[-1] - seq.t[0]), "lockstep": len(task.batch) or 1,
               **score(traj, self.suite.rte_window_s), **extra}
        step = max(1, len(traj.t) // 2000)
        np.savez_compressed(d / "trajectory.npz", t=traj.t[::step], p_est=traj.p_est[::step], p_gt=traj.p_gt[::step])
        row["trajectory"] = str((d / "trajectory.npz").relative_to(self.out))
        return self.cache.finish("eval", key, row)


def true_attitude(seq) -> np.ndarray:
    """World-from-sensor ground-truth attitude on every sample; lost frames (NaN on real
    recordings) hold the nearest earlier valid one (the first valid before any)."""
    q = np.asarray(seq.gt_q, dtype=float)
    ok = np.isfinite(q).all(axis=1) & (np.linalg.norm(q, axis=1) > 0)
    if not ok.any():
        raise BenchmarkError(f"{seq.name}: no valid ground-truth attitude")
    idx = np.where(ok, np.arange(len(q)), -1)
    idx = np.maximum.accumulate(idx)
    idx[idx < 0] = int(np.flatnonzero(ok)[0])
    return frames.quat_to_rotmat(q[idx])


def score(traj: TrajectoryResult, rte_window_s: float) -> dict:
    """ATE/RTE/drift of one trajectory on its samples with valid ground truth (Euclidean, no
    alignment: the filter starts from the ground-truth pose)."""
    ok = traj.valid & np.isfinite(traj.p_est).all(axis=1) & np.isfinite(traj.p_gt).all(axis=1)
    est, gt, t = traj.p_est[ok], traj.p_gt[ok], traj.t[ok]
    if len(t) < 2 or not np.isfinite(traj.p_est).all():
        return {"ate": float("nan"), "rte": float("nan"), "drift_pct": float("nan"), "length_m": float("nan"),
                "diverged": True}
    length = float(np.linalg.norm(np.diff(gt, axis=0), axis=1).sum())
    return {
        "ate": float(metrics.ate(est, gt)),
        "ate_2d": float(metrics.ate(est, gt, dims=2)),
        "rte": float(metrics.rte(est, gt, t=t, window_s=rte_window_s)),
        "drift_pct": float(metrics.drift_percent(est, gt)),
        "length_m": length,
        "duration_s": float(t[-1] - t[0]),
        "diverged": False,
    }


def _jsonable(obj):
    return json.loads(json.dumps(obj, default=lambda o: o.tolist() if hasattr(o, "tolist") else str(o)))


def git_revision() -> str:
    try:
        out = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, check=True,
                             cwd=Path(__file__).resolve().parent)
        dirty = subprocess.run(["git", "status", "--porcelain"], capture_output=True, text=True, check=False,
                               cwd=Path(__file__).resolve().parent).stdout.strip()
        return out.stdout.strip() + ("-dirty" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def machine() -> dict:
    """What a run cannot pin but its numbers depend on: library versions, CPU, threads, BLAS."""
    import mujoco
    import scipy

    info = torch.__config__.parallel_info().splitlines()
    return {"platform": _platform.platform(), "processor": _platform.processor() or _platform.machine(),
            "cpu_model": _cpu_model(), "cpus": os.cpu_count(), "torch": torch.__version__,
            "torch_threads": torch.get_num_threads(), "torch_interop_threads": torch.get_num_interop_threads(),
            "python": _platform.python_version(), "numpy": np.__version__, "scipy": scipy.__version__,
            "mujoco": mujoco.__version__,
            "torch_blas": _config_value(torch.__config__.show(), "BLAS_INFO"),
            "torch_math_libraries": [line.strip() for line in info if "Math Kernel" in line or "MKL-DNN" in line],
            "torch_parallel_backend": next((line.split(":", 1)[1].strip() for line in info
                                            if line.startswith("ATen parallel backend")), None),
            "numpy_blas": _numpy_blas(), "blas_threadpools": _threadpools(),
            "deterministic_algorithms": torch.are_deterministic_algorithms_enabled(),
            "float32_matmul_precision": torch.get_float32_matmul_precision(),
            "env": {k: os.environ[k] for k in THREAD_ENV if k in os.environ}}


THREAD_ENV = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_CBWR", "CUBLAS_WORKSPACE_CONFIG")
"""Environment variables that change numerics or threading, recorded when set."""


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return _platform.processor() or _platform.machine()


def _config_value(text: str, key: str) -> str | None:
    """``KEY=value`` from torch's build summary (``torch.__config__.show()``)."""
    m = re.search(rf"\b{re.escape(key)}=([^,\s]+)", text)
    return m.group(1) if m else None


def _numpy_blas() -> dict | None:
    try:
        deps = np.show_config(mode="dicts")["Build Dependencies"]
    except (TypeError, KeyError, AttributeError):  # numpy < 1.25 prints instead
        return None
    return {k: {f: deps[k].get(f) for f in ("name", "version", "openblas configuration") if f in deps[k]}
            for k in ("blas", "lapack") if k in deps}


def _threadpools() -> list | None:
    """The BLAS/OpenMP thread pools loaded in this process (threadpoolctl, when installed)."""
    try:
        from threadpoolctl import threadpool_info
    except ImportError:
        return None
    return [{k: p.get(k) for k in ("internal_api", "version", "num_threads", "threading_layer")}
            for p in threadpool_info()]


DEFAULT_THREADS = 2
"""torch intra-op threads of a suite run when neither the suite nor the CLI sets them (the
quick suite's 2-core target; a thread count changes summation order, so it is pinned)."""


@contextmanager
def pinned_runtime(threads: int = DEFAULT_THREADS):
    """Pin what a run's numbers depend on and can be pinned in-process, restoring it after:
    torch intra-op threads, deterministic algorithms (``warn_only``: a kernel without a
    deterministic version warns instead of failing), float32 matmul precision "highest" (no
    TF32). Data order is seeded by the trainer; BLAS builds and CPU models cannot be pinned and
    are recorded by :func:`machine`."""
    if threads < 1:
        raise BenchmarkError(f"threads must be >= 1, got {threads}")
    prev = (torch.get_num_threads(), torch.are_deterministic_algorithms_enabled(),
            torch.is_deterministic_algorithms_warn_only_enabled(), torch.get_float32_matmul_precision())
    torch.set_num_threads(threads)
    torch.use_deterministic_algorithms(True, warn_only=True)
    torch.set_float32_matmul_precision("highest")
    try:
        yield
    finally:
        torch.set_num_threads(prev[0])
        torch.use_deterministic_algorithms(prev[1], warn_only=prev[2])
        torch.set_float32_matmul_precision(prev[3])


# -------------------------------------------------------------------- the suite
def run_suite(suite: Suite, out: str | Path, log=print, progress: bool = True, threads: int | None = None,
              seeds: int = 1) -> dict:
    """Run every experiment the suite enables; returns the results dict (also written to disk).

    ``threads`` (else the suite's ``threads``, else :data:`DEFAULT_THREADS`) pins torch's
    intra-op threads for the run; see :func:`pinned_runtime` for what else is pinned.
    ``seeds`` > 1 trains and scores every model with the training seeds ``suite.seed + k``,
    k < seeds (the data stay the same and are made once); the rows carry ``train_seed`` and the
    report gives the spread across seeds (:func:`combine_seeds`)."""
    if seeds < 1:
        raise BenchmarkError(f"suite {suite.name}: seeds must be >= 1, got {seeds}")
    n_threads = threads or suite.threads or DEFAULT_THREADS
    with pinned_runtime(n_threads):
        if seeds == 1:
            return _run_suite(suite, out, log, progress)
        from .report import write_report

        runs = []
        for k in range(seeds):
            log(f"[seeds] training seed {suite.seed + k} ({k + 1}/{seeds})")
            runs.append(_run_suite(dataclasses.replace(suite, seed=suite.seed + k), out, log, progress, write=False))
        results = combine_seeds(runs)
        write_report(results, Path(out))
        return results


def combine_seeds(runs: list[dict]) -> dict:
    """One results dict from runs that differ only in the training seed: every row tagged with
    its ``train_seed``; models of the first seed keep their labels, the others' are suffixed
    ``@seed N``; timings summed; the suite and seed of the first run, ``train_seeds`` listed."""
    first = runs[0]
    rows, models, notes = [], {}, []
    for run in runs:
        seed = run["seed"]
        rows += [{**r, "train_seed": seed} for r in run["rows"]]
        suffix = "" if run is first else f" @seed {seed}"
        models.update({label + suffix: m for label, m in run["models"].items()})
        notes += [n for n in run["notes"] if n not in notes]
    timings = {k: sum(r["timings"].get(k, 0.0) for r in runs) for k in first["timings"]}
    loo = _sim_to_real_summary(rows, [])
    for ds, per in (loo or {}).items():  # the folds are the same in every seed
        per["folds"] = (first.get("sim_to_real_loo") or {}).get(ds, {}).get("folds", [])
    return {**first, "rows": rows, "models": models, "notes": notes, "timings": timings,
            "train_seeds": [r["seed"] for r in runs], "sim_to_real_loo": loo}


def _run_suite(suite: Suite, out: str | Path, log, progress: bool, write: bool = True) -> dict:
    from ..models.flops import count_parameters, flops_per_window
    from .report import write_report

    t_start = time.perf_counter()
    h = Harness(suite, out, log=log, progress=progress)
    h.out.mkdir(parents=True, exist_ok=True)
    h.prepare_data()
    exp = suite.experiments

    platforms = sorted({r.platform for r in h.stores()})
    if not platforms:
        raise BenchmarkError(f"suite {suite.name}: needs at least one simulated dataset to train on")
    t0 = time.perf_counter()
    jobs: list[TrainJob] = []
    if len(platforms) > 1:
        jobs.append(TrainJob("classifier", ModelSpec("classifier", suite.classifier_preset, loss="cross_entropy"),
                             h.stores(), task="classifier", platforms=platforms))
    jobs += [TrainJob(f"expert/{p}", suite.expert, h.stores(p)) for p in platforms]
    jobs += [TrainJob(b.title, b, h.stores()) for b in suite.baselines]
    ablation_specs = {
        "no_dual": ("w/o dual-stage", {"dual_stage": False}, None),
        "no_hier": ("w/o hierarchy", {"hierarchical": False}, None),
        "mse": ("w/o uncertainty loss", {}, "mse"),
    }
    variant_prefixes: dict[str, str] = {}  # variant title -> label prefix of its experts
    for ab in exp.ablations:
        if ab in ablation_specs:
            title, overrides, loss = ablation_specs[ab]
            # a variant with its own loss drops the expert's loss_params: they belong to its loss
            spec = dataclasses.replace(suite.expert, overrides={**suite.expert.overrides, **overrides},
                                       loss=loss or suite.expert.loss,
                                       loss_params={} if loss else dict(suite.expert.loss_params))
            variant_prefixes[title] = ab
            jobs += [TrainJob(f"{ab}/{p}", spec, h.stores(p)) for p in platforms]
    if exp.loss_coverage:
        spec = dataclasses.replace(suite.expert, loss="tlio_nll", loss_params={})
        variant_prefixes["TLIO loss"] = "tlio_loss"
        jobs += [TrainJob(f"tlio_loss/{p}", spec, h.stores(p)) for p in platforms]
    if exp.joint_model:
        jobs.append(TrainJob("joint", suite.expert, h.stores()))
    with_real = exp.sim_to_real and bool(h.stores(roles=("real-train",)))
    if with_real:
        jobs += [TrainJob(f"sim+real/{p}", suite.expert, h.stores(p, roles=("sim", "real-train"))) for p in platforms]
    folds = []
    if exp.sim_to_real_loo:
        from .sim_to_real import build_folds, fold_label, training_only

        if "pedestrian" not in platforms:
            h.notes.append("sim-to-real: no simulated pedestrian set to train on; no leave-one-out folds")
        else:
            folds, fold_notes = build_folds(h, exp.sim_to_real_folds)
            h.notes.extend(fold_notes)
            sim_train = [training_only(h, r) for r in h.stores("pedestrian")] if folds else []  # real validates
            for f in folds:
                jobs.append(TrainJob(fold_label(f, "real only"), suite.expert, [f.train_ref]))
                jobs.append(TrainJob(fold_label(f, "sim + real"), suite.expert, sim_train + [f.train_ref]))

    trained = h.train_all(jobs, workers=suite.workers)
    if folds:  # fine-tuned from the simulation-only expert, so after it
        trained |= h.train_all([TrainJob(fold_label(f, "sim, then real"), suite.expert, [f.train_ref],
                                         init_from="expert/pedestrian", lr_factor=exp.sim_to_real_finetune_lr)
                                for f in folds], workers=suite.workers)
    classifier = trained.get("classifier")
    experts = {p: trained[f"expert/{p}"] for p in platforms}
    baselines = {b.title: trained[b.title] for b in suite.baselines}
    variants = {title: {p: trained[f"{prefix}/{p}"] for p in platforms} for title, prefix in variant_prefixes.items()}
    joint = trained.get("joint")
    sim_real = {p: trained[f"sim+real/{p}"] for p in platforms} if with_real else None
    h.timings["train_s"] = time.perf_counter() - t0

    # ---- evaluation
    t0 = time.perf_counter()
    rows: list[dict] = []
    decisions: list[dict] = []
    plat_index = {p: k for k, p in enumerate(platforms)}

    inference = exp.inference

    def routed_runner(ex: dict[str, TrainedModel]):
        if classifier is None:
            (only,) = ex.values()
            return single_runner(only)
        sources = SourceFactory(inference, platforms, {p: m.model for p, m in ex.items()}, classifier.model,
                                {p: m.fixed_cov for p, m in ex.items() if m.fixed_cov is not None}, h.stage_threads)

        def extra_of(src, res, seq) -> dict:
            extra = _filter_extra(res)
            truth = plat_index.get(seq.platform)
            picks = [k for _, k, _ in src.decisions]
            extra["windows"] = len(picks)
            extra["correct"] = int(sum(k == truth for k in picks)) if truth is not None else None
            extra["mean_confidence"] = float(np.mean([c for _, _, c in src.decisions])) if picks else None
            extra["classifier_correct"] = int(sum(k == truth for k in src.memory.raw)) if truth is not None else None
            return extra

        def run(seq):
            src = sources()
            traj, res = run_ekf(seq, src, h.ekf_for(seq))
            return traj, extra_of(src, res, seq)

        def many(seqs):
            srcs = [sources() for _ in seqs]
            scored = run_ekf_many(seqs, srcs, [h.ekf_for(s) for s in seqs])
            return [(traj, extra_of(src, res, seq)) for src, seq, (traj, res) in zip(srcs, seqs, scored)]
        run.many, run.prepare = many, sources.prepare
        return run

    def single_runner(tm: TrainedModel, only: str | None = None):
        only = only or platforms[0]
        sources = SourceFactory(inference, [only], {only: tm.model}, None,
                                {} if tm.fixed_cov is None else {only: tm.fixed_cov}, h.stage_threads)

        def run(seq):
            traj, res = run_ekf(seq, sources(), h.ekf_for(seq))
            return traj, _filter_extra(res)

        def many(seqs):
            scored = run_ekf_many(seqs, [sources() for _ in seqs], [h.ekf_for(s) for s in seqs])
            return [(traj, _filter_extra(res)) for traj, res in scored]
        run.many, run.prepare = many, sources.prepare
        return run

    def oracle_runner(target: str):
        """Rungs (a) and (b): the filter fed ground-truth displacements (1 cm noise) of the IMU
        itself (scored on the IMU's trajectory) or of the odometry target."""
        def run(seq):
            traj, res = run_oracle(seq, h.ekf_for(seq), target)
            return traj, _filter_extra(res)
        return run

    def error_free_oracle_runner(ref: DataRef):
        """Rung (a0): rung (a) on an error-free copy of the same simulated motion, with the same
        filter settings: the filter's own share of rung (a); the rest is the IMU's errors."""
        from ..sim.generate import config_from_store, error_free_twin

        def run(seq):
            gen = config_from_store(DatasetStore(ref.path))  # read on a cache miss only
            twin = error_free_twin(seq, gen.platform, gen.duration, gen.imu_name, gen.options)
            traj, res = run_oracle(twin, h.ekf_for(seq))
            return traj, _filter_extra(res)
        return run

    def bias_free_oracle_runner(seq):
        """Rung (a1): rung (a) with the simulated gyro bias subtracted from the gyro, every other
        error kept: what the bias alone costs the filter (its vertical part is unobservable)."""
        bias = seq.extras.get("gt_gyro_bias")
        if bias is None:
            raise BenchmarkError(f"{seq.name}: no simulated gyro bias (extras 'gt_gyro_bias') to remove")
        traj, res = run_oracle(seq.replace(gyro=seq.gyro - bias), h.ekf_for(seq))
        return traj, _filter_extra(res)

    def network_gt_attitude_runner(ex: dict[str, TrainedModel], routed: bool = True):
        """Rung (c): network-only with the ground-truth attitude (``routed=False``: the one
        model of ``ex`` on every window, no classifier)."""
        def run(seq):
            model = next(iter(ex.values())).model if classifier is None or not routed else Router(
                classifier.model, {p: m.model for p, m in ex.items()}, platforms, stream=True)
            starts, X, R_yaw, _ = network_only_windows(seq, attitude=true_attitude)
            disp = predict_displacements(X, model)
            traj = integrate_displacements(seq, starts, disp, R_yaw, {"attitude": "ground_truth"})
            return traj, {"attitude": "ground_truth", **window_errors(seq, starts, disp, R_yaw)}
        return run

    def network_only_runner(ex: dict[str, TrainedModel], routed: bool = True):
        """Rung (d): the displacements integrated with the device attitude, no EKF (``routed=False``:
        the one model of ``ex`` on every window, no classifier)."""
        def run(seq):
            if classifier is None or not routed:
                (only,) = ex.values()
                traj = run_network_only(seq, only.model)
            else:
                router = Router(classifier.model, {p: m.model for p, m in ex.items()}, platforms, stream=True)
                traj = run_network_only(seq, router)
            return traj, {"attitude": traj.extra["attitude"]}
        return run

    methods: list[tuple[str, list, object, str]] = []  # (title, key parts, runner, group)
    xio_key = [classifier.key if classifier else None] + [experts[p].key for p in platforms]
    methods.append(("X-IONet", xio_key, routed_runner(experts), "main"))
    def standing_still_runner(seq):
        return standing_still(seq), {}
    methods.append((STANDING_STILL, [], standing_still_runner, REFERENCE_GROUP))
    if exp.oracle_ladder:
        methods.append((RUNG_A0, [], error_free_oracle_runner, "ladder"))
        methods.append((RUNG_A1, [], bias_free_oracle_runner, "ladder"))
        methods.append((RUNG_A, [], oracle_runner("imu"), "ladder"))
        methods.append((LADDER[3], [], oracle_runner("target"), "ladder"))
        methods.append((LADDER[4], xio_key, network_gt_attitude_runner(experts), "ladder"))
        if "no_ekf" not in exp.ablations:
            methods.append(("w/o EKF", xio_key, network_only_runner(experts), "ablation"))
    for title, tm in baselines.items():
        methods.append((title, [tm.key], single_runner(tm), "main"))
        if exp.oracle_ladder:  # every model's rung (d), so the EKF is judged against it per model
            methods.append((network_only_title(title), [tm.key], network_only_runner({title: tm}, routed=False),
                            NETWORK_ONLY_GROUP))
    if "no_ekf" in exp.ablations:
        methods.append(("w/o EKF", xio_key, network_only_runner(experts), "ablation"))
    for title, ex in variants.items():
        keys = [classifier.key if classifier else None] + [ex[p].key for p in platforms]
        methods.append((title, keys, routed_runner(ex), "ablation" if title != "TLIO loss" else "coverage"))
    if joint is not None:
        methods.append(("joint model", [joint.key], single_runner(joint), "joint"))
    if sim_real is not None:
        keys = [classifier.key if classifier else None] + [sim_real[p].key for p in platforms]
        methods.append(("X-IONet (sim+real)", keys, routed_runner(sim_real), "sim_to_real"))
    if exp.cross_platform and "pedestrian" in experts:
        methods.append(("pedestrian expert", [experts["pedestrian"].key], single_runner(experts["pedestrian"]),
                        "cross_platform"))

    tasks: list[EvalTask] = []
    tests = h.test_sequences()
    for title, key_parts, runner, group in methods:
        for ref, name in tests:
            if group == "cross_platform" and ref.platform != "quadruped":
                continue
            if group == "sim_to_real" and ref.role != "real-test":
                continue
            if runner in (error_free_oracle_runner, bias_free_oracle_runner) and ref.role != "sim":
                continue  # only a simulation can rerun without its sensor's errors, or knows its gyro bias
            run = runner(ref) if runner is error_free_oracle_runner else runner
            tasks.append(EvalTask(title, key_parts, ref, name, run, group))
    if folds:
        from .sim_to_real import ARMS, GROUP, GROUP_NETWORK

        sim_only_runner = single_runner(experts["pedestrian"], "pedestrian")
        sim_only_network = network_gt_attitude_runner({"pedestrian": experts["pedestrian"]}, routed=False)
        scored = {(ref.key, name) for ref, name in tests}
        for f in folds:
            if (f.test_ref.key, f.left_out) not in scored:  # the reference of every fold, capped tests or not
                tasks.append(EvalTask(STANDING_STILL, [], f.test_ref, f.left_out, standing_still_runner,
                                      REFERENCE_GROUP))
            for arm in ARMS:
                tm = experts["pedestrian"] if arm == "sim only" else trained[fold_label(f, arm)]
                ekf_run = sim_only_runner if arm == "sim only" else single_runner(tm, "pedestrian")
                net_run = sim_only_network if arm == "sim only" else network_gt_attitude_runner(
                    {"pedestrian": tm}, routed=False)
                tasks.append(EvalTask(arm, [tm.key], f.test_ref, f.left_out, ekf_run, GROUP))
                tasks.append(EvalTask(arm, [tm.key, "network, true attitude"], f.test_ref, f.left_out, net_run,
                                      GROUP_NETWORK))
    for n, (task, (kind, value)) in enumerate(h.evaluate_all(tasks, workers=suite.workers), start=1):
        if kind == "note":
            h.notes.append(value)
            continue
        row = value
        rows.append({**row, "group": task.group})
        if task.group == "main" and task.method == "X-IONet" and row.get("windows"):
            decisions.append({k: row.get(k) for k in ("dataset", "sequence", "platform", "windows", "correct",
                                                      "classifier_correct", "mean_confidence")})
        log(f"[eval {n}/{len(tasks)}] {task.method:>22s} {task.ref.name}/{task.name}: "
            f"ATE {row['ate']:.2f} m, RTE {row['rte']:.2f} m")

    # coverage of the experts' own covariances is cheap and always reported; TLIO-loss experts
    # join the table when the suite trains them
    coverage_sets = {"Huber-Gaussian": experts}
    if "TLIO loss" in variants:
        coverage_sets["TLIO loss"] = variants["TLIO loss"]
    with pinned_runtime(h.stage_threads):  # like every other scoring: the numbers follow the stage threads
        coverage_rows = window_coverage(h, coverage_sets, platforms)
    h.timings["eval_s"] = time.perf_counter() - t0
    h.timings["total_s"] = time.perf_counter() - t_start

    results = {
        "suite": dataclasses.asdict(suite),
        "seed": suite.seed,
        "git_revision": git_revision(),
        "version": __version__,
        "machine": machine(),
        "timings": h.timings,
        "stage_threads": h.stage_threads,
        "notes": h.notes,
        "platforms": platforms,
        "models": {label: {"seconds": m.seconds, "threads": m.threads, "checkpoint": str(m.checkpoint.relative_to(h.out)),
                           "fixed_covariance": m.fixed_cov is not None, "history": m.history,
                           "chosen_epoch": m.chosen_epoch,
                           "parameters": count_parameters(m.model), "flops_per_window": flops_per_window(m.model)}
                   for label, m in h.models.items()},
        "method_models": {"X-IONet": ([classifier.label] if classifier else []) + [experts[p].label for p in platforms],
                          **{title: [tm.label] for title, tm in baselines.items()}},
        "rows": rows,
        "classification": decisions,
        "coverage": coverage_rows,
        "sim_to_real_loo": _sim_to_real_summary(rows, folds),
        "metric_definitions": METRIC_DEFINITIONS,
    }
    if write:
        write_report(results, h.out)
    return results


METRIC_DEFINITIONS = {
    "ate": "absolute trajectory error: RMSE of the 3-D position error over all samples with ground truth, "
           "no alignment (the filter starts from the ground-truth pose), metres (Euclidean, not RoNIN's 1/sqrt(2) form)",
    "rte": "relative trajectory error: RMSE over windows of rte_window_s (60 s) sliding by one sample of the error of "
           "the displacement over the window, metres; sequences shorter than a window scale the end drift to one "
           "window (RoNIN's rule)",
    "drift_pct": "final position error as a percentage of the distance travelled",
    "coverage": "fraction of test windows whose displacement error lies within 3 predicted standard deviations, per axis",
}


def _sim_to_real_summary(rows: list[dict], folds: list) -> dict | None:
    """The leave-one-out table for ``results.json``, with what each fold trained and validated on."""
    from .sim_to_real import summary

    s = summary(rows)
    if s is not None:
        for ds, per in s.items():
            per["folds"] = [{"left_out": f.left_out, "train": f.train_names, "val": f.val_name}
                            for f in folds if f.test_ref.name == ds]
    return s


def _filter_extra(res) -> dict:
    stats = res.stats if isinstance(res.stats, dict) else dataclasses.asdict(res.stats)
    return {"ekf": {k: int(v) if isinstance(v, (int, np.integer)) else v for k, v in stats.items()}}


@torch.no_grad()
def window_coverage(h: Harness, expert_sets: dict[str, dict[str, TrainedModel]], platforms: list[str]) -> list[dict]:
    """3-sigma coverage and NEES of predicted displacement covariances on test windows
    (ground-truth attitude, as in training), per loss and platform."""
    from ..data.dataset import WindowDataset
    from ..data.windows import WindowSpec

    rows = []
    for loss_name, experts in expert_sets.items():
        for p in platforms:
            tm = experts[p]
            errs, covs, modes = [], [], []
            for ref in h.stores(p):
                store = DatasetStore(ref.path)
                if not store.names(split="test"):
                    continue  # a training-only set
                ds = WindowDataset(ref.path, split="test", spec=WindowSpec(stride=100))
                mode_of = window_modes(store, ds)
                for batch in torch.utils.data.DataLoader(ds, batch_size=256):
                    out = tm.model(batch["x"])
                    if "cov" not in out:
                        break
                    errs.append((out["disp"] - batch["y"]).numpy())
                    covs.append(out["cov"].numpy())
                    modes.extend(mode_of(int(s), int(i)) for s, i in zip(batch["seq"], batch["start"]))
            if not errs:
                continue
            e, c = np.concatenate(errs).astype(float), np.concatenate(covs).astype(float)
            cov_axes = metrics.coverage(e, c, n_sigma=3)
            norm = np.linalg.norm(e, axis=1)
            rows.append({"loss": loss_name, "platform": p, "windows": len(e),
                         "coverage_3sigma": [float(v) for v in np.atleast_1d(cov_axes)],
                         "mean_nees": float(np.mean(metrics.nees(e, c))),
                         "mean_error_m": float(norm.mean()), **errors_by_mode(norm, modes)})
    return rows


def errors_by_mode(norm: np.ndarray, modes: list[str | None]) -> dict:
    """Mean window error per simulated carrying mode, and over the walking ones (issue 14's
    pedestrian target is for walking modes); empty without modes (robots, real data)."""
    from ..sim.placements import PLACEMENTS

    known = sorted({m for m in modes if m is not None})
    if not known:
        return {}
    labels = np.array([m or "" for m in modes])
    walking = np.isin(labels, [m for m in known if not PLACEMENTS[m].running])
    out = {"per_mode": {m: {"windows": int(np.sum(labels == m)), "mean_error_m": float(norm[labels == m].mean())}
                        for m in known}}
    if walking.any():
        out["walking"] = {"windows": int(walking.sum()), "mean_error_m": float(norm[walking].mean())}
    return out


def window_modes(store: DatasetStore, ds) -> Callable[[int, int], str | None]:
    """``(sequence index, start) -> carrying mode`` of a test window: the simulated placement at
    the window's middle sample (``extras['placement']``), or None (robots, real data)."""
    from ..sim.placements import PLACEMENT_NAMES

    codes: dict[int, np.ndarray | None] = {}
    names = list(getattr(ds, "sequence_names", []))
    half = int(ds.spec.length) // 2

    def mode_of(s: int, i: int) -> str | None:
        if s not in codes:
            code = store.load(names[s]).extras.get("placement") if s < len(names) else None
            codes[s] = None if code is None else np.asarray(code)
        code = codes[s]
        if code is None or i + half >= len(code):
            return None
        k = int(code[i + half])
        return PLACEMENT_NAMES[k] if 0 <= k < len(PLACEMENT_NAMES) else None
    return mode_of

"""Benchmark suite definitions: what to generate or read, what to train, what to score.

A suite is a TOML file (``benchmarks/suites/*.toml``) parsed into :class:`Suite`. Every field has
its default here, documented once; unknown keys are errors naming the file and the field.

A suite is validated whole when it is built (:meth:`Suite.validate`), before any data is made
or any model trained: every model name, preset, loss and override, the classifier preset,
every simulated dataset as the generator would check it (platform, IMU preset, sequence
count, duration, seed, simulator options), every real dataset's format and role, dataset
names, the training budget, the EKF overrides and the experiments. There is no default
expert: a suite without ``[expert]`` is an error.
"""

from __future__ import annotations

import inspect
from dataclasses import dataclass, field
from pathlib import Path

from ..config import load_toml
from ..data.sequence import PLATFORMS
from ..errors import BenchmarkError, XIONetSimError

REPO_ROOT = Path(__file__).resolve().parents[2]
SUITE_DIR = REPO_ROOT / "benchmarks" / "suites"
SHARED_TYREX = REPO_ROOT.parent / "shared" / "realdata" / "tyrex"


@dataclass
class SimDataset:
    """A simulated set made with ``xionet-sim generate``.

    Attributes:
        name: label in tables.
        platform: simulator name: ``pedestrian``, ``go2``, ``anymal``.
        sequences: number of sequences.
        duration: seconds per sequence.
        imu: IMU preset (``phone``, ``mems``, ``tactical``, ``ideal``).
        seed: generator seed.
        options: simulator options (scenario family, terrain, ...).
        splits: train/val/test fractions (the generator's, default 70/15/15). ``[0, 0, 1]`` makes
            a test-only set and ``[0.85, 0.15, 0]`` a training set: many short training
            sequences (many simulated people or robots) beside a few long test ones buy more
            variety for the same simulation time than one set of long sequences.
    """

    name: str
    platform: str
    sequences: int = 10
    duration: float = 120.0
    imu: str = "mems"
    seed: int = 0
    options: dict = field(default_factory=dict)
    splits: list[float] = field(default_factory=lambda: [0.7, 0.15, 0.15])


@dataclass
class RealDataset:
    """A real dataset read through ``data/formats``; skipped with a note when ``path`` is absent.

    Attributes:
        name: label in tables.
        format: reader name (``tyrex``, ``ronin``, ``tlio``, ``grandtour``, ``go2csv``).
        path: dataset root; relative paths are tried against the working directory, then the
            repository root. ``"{shared_tyrex}"`` names the project's shared Tyrex copy.
        role: ``test`` (score only) or ``train`` (also add to training data, for sim-to-real).
    """

    name: str
    format: str
    path: str
    role: str = "test"

    def resolve(self) -> Path | None:
        raw = self.path.replace("{shared_tyrex}", str(SHARED_TYREX))
        for candidate in (Path(raw), REPO_ROOT / raw):
            if candidate.exists():
                return candidate.resolve()
        return None


@dataclass
class Training:
    """The training budget shared by every model in a suite (the paper: same settings for all).

    Attributes:
        epochs: maximum epochs (paper: 100).
        max_windows_per_epoch: windows drawn per epoch (0 = all); the CPU budget knob.
        max_val_windows: evenly spaced validation windows per epoch (0 = all).
        batch_size: paper 128.
        lr: Adam learning rate (paper 1e-4; the quick CPU suite uses a larger one, decayed to 0
            by a warm-up + cosine schedule, to make the most of its few steps).
        stride: window stride in samples for training windows.
        patience: early-stopping patience in epochs (0: off; the best validation checkpoint is kept either way).
        num_workers: DataLoader workers.
        random_yaw: random-yaw augmentation.
        random_yaw_platforms: the platforms it applies to (empty: all, every shipped suite;
            ``data.dataset.Augment.random_yaw_platforms`` has what leaving robots out did). The
            same for every model: a baseline trained on both platforms gets it on the same
            windows as the experts.
        gyro_bias_sigma, accel_bias_sigma, gravity_tilt_deg: the bias and tilt augmentations
            of ``data.dataset.Augment`` (rad/s, m/s^2, deg; 0: off), sized to what the EKF's
            attitude and bias estimates leave (the network sees windows rotated by the filter's
            attitude, off by a few degrees, with the residual bias after the filter's estimate).
        scheduler, warmup_fraction: the LR schedule (``TrainConfig.scheduler``; ``warmup_cosine``
            suits short runs) and its warm-up share of all steps.
        tlio_detach_fraction: share of the epochs in which the ``tlio_nll`` loss fits the mean
            alone (TLIO: 10 of its 100 epochs). Short budgets need a larger share: with 0.1 the
            variance absorbs the error before the mean has converged.
        device: ``auto`` (CUDA when available) or ``cpu``.
    """

    epochs: int = 100
    max_windows_per_epoch: int = 0
    max_val_windows: int = 0
    batch_size: int = 128
    lr: float = 1e-4
    stride: int = 10
    patience: int = 10
    num_workers: int = 0
    random_yaw: bool = True
    random_yaw_platforms: tuple[str, ...] = ()
    gyro_bias_sigma: float = 0.0
    accel_bias_sigma: float = 0.0
    gravity_tilt_deg: float = 0.0
    scheduler: str = "plateau"
    warmup_fraction: float = 0.05
    tlio_detach_fraction: float = 0.1
    device: str = "auto"

    def train_kwargs(self, task: str = "regressor", loss: str = "tlio_nll") -> dict:
        """The ``TrainConfig`` fields this budget sets (augmentations for regressors only; the
        detach share only for the loss it applies to, so that it stays out of other models'
        cache keys)."""
        from ..data.dataset import Augment

        aug = Augment(random_yaw=self.random_yaw, random_yaw_platforms=tuple(self.random_yaw_platforms),
                      gyro_bias_sigma=self.gyro_bias_sigma,
                      accel_bias_sigma=self.accel_bias_sigma, gravity_tilt_deg=self.gravity_tilt_deg)
        return {"epochs": self.epochs, "max_windows_per_epoch": self.max_windows_per_epoch,
                "max_val_windows": self.max_val_windows, "batch_size": self.batch_size, "lr": self.lr,
                "window_stride": self.stride, "patience": self.patience, "num_workers": self.num_workers,
                "scheduler": self.scheduler, "warmup_fraction": self.warmup_fraction,
                **({"tlio_detach_fraction": self.tlio_detach_fraction} if loss == "tlio_nll" else {}),
                "augment": aug if task == "regressor" else Augment(),
                "device": "cpu" if self.device == "cpu" else "auto"}


@dataclass
class ModelSpec:
    """One network to train: a registry name, a preset, overrides, a loss and its keyword
    arguments (``loss_params``, e.g. ``huber_gaussian``'s ``delta`` and ``lam``)."""

    model: str
    preset: str = "cpu"
    loss: str = "huber_gaussian"
    label: str = ""
    overrides: dict = field(default_factory=dict)
    loss_params: dict = field(default_factory=dict)

    @property
    def title(self) -> str:
        return self.label or self.model


@dataclass
class Experiments:
    """Which of the paper's experiments to run.

    Attributes:
        ablations: any of ``no_dual`` (w/o dual-stage attention), ``no_hier`` (w/o hierarchical
            encoder-decoder), ``no_ekf`` (network only), ``mse`` (w/o uncertainty loss).
        loss_coverage: 3-sigma coverage of Huber-Gaussian vs TLIO-loss experts.
        joint_model: one X-IONet trained on all platforms vs the routed experts (paper Fig. 7).
        cross_platform: the pedestrian expert on quadruped data (the paper's failure case).
        sim_to_real: experts trained on simulated only vs simulated + real-train datasets.
        sim_to_real_loo: the leave-one-recording-out experiment of ``eval.sim_to_real`` on
            every real pedestrian test set: per recording, pedestrian experts trained on
            simulation alone, on the other recordings alone and on both, scored on it.
        sim_to_real_folds: with ``sim_to_real_loo``, the first this many recordings of a set
            (in name order) are left out in turn (0: every recording, the experiment proper).
        sim_to_real_finetune_lr: the ``sim, then real`` arm's learning rate as a factor of the
            suite's ``lr`` (same schedule and steps). 0.1, fine-tuning's usual tenth: at the
            full rate the fine-tuned expert's best validation epoch was its first or second
            in 4 of 8 folds (never so for a real-only model): the later, faster steps unlearnt
            what the pre-training gave (see the README).
        max_test_sequences: cap per dataset on sequences scored (0 = all).
        oracle_ladder: score the rungs below the pipeline on every test sequence (the filter on
            true displacements of the IMU and of the target, the network with the true
            attitude, the network with the pipeline's attitude) so that the report can say
            where the error comes from. On by default: a number without it says nothing.
        inference: how the networks the EKF fuses run, one window per update: ``torch``, or
            ``onnx`` (onnxruntime, the ``onnx`` extra; the same outputs within float tolerance,
            several times faster per window for these small networks). Batched network-only
            rungs always run in torch.
    """

    main_table: bool = True
    oracle_ladder: bool = True
    classification: bool = True
    ablations: list[str] = field(default_factory=list)
    loss_coverage: bool = False
    joint_model: bool = False
    cross_platform: bool = False
    sim_to_real: bool = False
    sim_to_real_loo: bool = False
    sim_to_real_folds: int = 0
    sim_to_real_finetune_lr: float = 0.1
    max_test_sequences: int = 0
    inference: str = "torch"


@dataclass
class Suite:
    """A whole benchmark: data, models, budget, filter settings and experiments.

    Attributes:
        name, description: shown in the report.
        seed: seed of every trainer (datasets carry their own).
        sim: simulated datasets.
        real: real datasets.
        classifier_preset: preset of the platform classifier.
        expert: the X-IONet expert (one trained per platform); required.
        baselines: single models trained on all platforms together, scored with the same EKF.
        training: the shared training budget.
        ekf: overrides of :class:`~xionet_sim.filter.ekf.EkfConfig` fields.
        experiments: which experiments run.
        rte_window_s: RTE window (the paper: 60 s).
        threads: torch intra-op threads for the whole run (0: the CLI's ``--threads``, else
            ``benchmark.DEFAULT_THREADS`` = 2). Pinned because the thread count changes the
            order of floating-point sums and so the trained weights.
        workers: processes that train models, and then score sequences, side by side, each
            pinned to ``threads // workers`` intra-op threads (at least 1). Trainings and
            sequences are independent, so on a CPU two single-thread jobs finish far sooner
            than the same jobs in turn on two threads (these small networks use a second
            thread poorly). The numbers are those of a ``threads // workers``-thread run
            whatever the worker count: that thread count is part of every stage's cache key.
        seeds: training seeds (``seed``, ``seed + 1``, ...) every model is trained and scored
            with, so that the report gives the spread across them (``bench --seeds`` overrides).
    """

    name: str
    description: str = ""
    seed: int = 0
    sim: list[SimDataset] = field(default_factory=list)
    real: list[RealDataset] = field(default_factory=list)
    classifier_preset: str = "cpu"
    expert: ModelSpec | None = None
    baselines: list[ModelSpec] = field(default_factory=list)
    training: Training = field(default_factory=Training)
    ekf: dict = field(default_factory=dict)
    experiments: Experiments = field(default_factory=Experiments)
    rte_window_s: float = 60.0
    threads: int = 0
    workers: int = 1
    seeds: int = 1

    def __post_init__(self):
        self.validate()

    def validate(self) -> None:
        """Raise BenchmarkError naming the table and field of the first problem (see the module doc)."""
        where = f"suite {self.name}"
        known = set(ABLATION_OVERRIDES)
        bad = sorted(set(self.experiments.ablations) - known)
        if bad:
            raise BenchmarkError(f"{where}: [experiments] field 'ablations': unknown ablation(s) {bad}; known: {sorted(known)}")
        if self.experiments.inference not in INFERENCE_BACKENDS:
            raise BenchmarkError(f"{where}: [experiments] field 'inference' is {self.experiments.inference!r}, "
                                 f"expected one of {', '.join(INFERENCE_BACKENDS)}")
        if self.experiments.inference == "onnx":
            import importlib.util

            if not all(importlib.util.find_spec(m) for m in ("onnx", "onnxruntime")):
                raise BenchmarkError(f"{where}: [experiments] inference = 'onnx' needs onnxruntime and onnx: "
                                     "pip install 'xionet-sim[onnx]' (make demo installs them), or set inference = 'torch'")
        v = self.experiments.sim_to_real_finetune_lr
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0 < v <= 1:
            raise BenchmarkError(f"{where}: [experiments] field 'sim_to_real_finetune_lr' must be a factor in (0, 1], "
                                 f"got {v!r}")
        for f in ("max_test_sequences", "sim_to_real_folds"):
            v = getattr(self.experiments, f)
            if not isinstance(v, int) or isinstance(v, bool) or v < 0:
                raise BenchmarkError(f"{where}: [experiments] field '{f}' must be an integer >= 0, got {v!r}")
        if not self.sim:
            raise BenchmarkError(f"{where}: no [[sim]] dataset: the classifier and the experts train on simulated data")
        if self.expert is None:
            raise BenchmarkError(f"{where}: table [expert] missing: name the expert model, e.g. [expert] model = \"xionet\"")
        if not (isinstance(self.threads, int) and self.threads >= 0):
            raise BenchmarkError(f"{where}: field 'threads' must be an integer >= 0, got {self.threads!r}")
        if not (isinstance(self.workers, int) and self.workers >= 1):
            raise BenchmarkError(f"{where}: field 'workers' must be an integer >= 1, got {self.workers!r}")
        if not (isinstance(self.seeds, int) and self.seeds >= 1):
            raise BenchmarkError(f"{where}: field 'seeds' must be an integer >= 1, got {self.seeds!r}")
        if not (self.rte_window_s > 0):
            raise BenchmarkError(f"{where}: field 'rte_window_s' must be > 0, got {self.rte_window_s!r}")
        _check_model(where, "[expert]", self.expert)
        ablation_overrides = {k: v for a in self.experiments.ablations for k, v in ABLATION_OVERRIDES[a].items()}
        _check_overrides(where, "[experiments] ablations", self.expert.model, ablation_overrides)
        if self.experiments.loss_coverage:
            _check_model(where, "[expert] (with [experiments] loss_coverage)",
                         ModelSpec(self.expert.model, self.expert.preset, loss="tlio_nll"))
        _check_model(where, "classifier_preset", ModelSpec("classifier", self.classifier_preset, loss="cross_entropy"),
                     kind="classifier")
        for i, b in enumerate(self.baselines):
            _check_model(where, f"[[baselines]] {i} ({b.title})", b)
        titles = [b.title for b in self.baselines]
        dup = sorted({t for t in titles if titles.count(t) > 1})
        if dup:
            raise BenchmarkError(f"{where}: [[baselines]] label(s) {dup} used twice; set 'label' to tell them apart")
        names = [d.name for d in self.sim] + [d.name for d in self.real]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise BenchmarkError(f"{where}: dataset name(s) {dup} used twice")
        for ds in self.sim:
            _check_sim(where, ds)
        seeds = [(d.platform, d.seed) for d in self.sim]
        clash = sorted({f"{p} seed {k}" for p, k in seeds if seeds.count((p, k)) > 1})
        if clash:
            # sequence i of a set is drawn from (seed, i) alone: two such sets share their first
            # sequences, and a training set would leak into a test set
            raise BenchmarkError(f"{where}: [[sim]] datasets share {', '.join(clash)}: they would hold the same "
                                 "sequences; give each its own 'seed'")
        for rd in self.real:
            _check_real(where, rd)
        _check_training(where, self.training)
        _check_ekf(where, self.ekf)


INFERENCE_BACKENDS = ("torch", "onnx")

ABLATION_OVERRIDES: dict[str, dict] = {"no_dual": {"dual_stage": False}, "no_hier": {"hierarchical": False},
                                       "no_ekf": {}, "mse": {}}
"""Ablation name -> the expert overrides it trains with (checked against the expert's factory)."""


def _check_model(where: str, table: str, spec: ModelSpec, kind: str = "regressor") -> None:
    from ..models import losses, registry

    try:
        entry = registry.get(spec.model)
        registry.preset_kwargs(spec.model, spec.preset)
    except XIONetSimError as exc:
        raise BenchmarkError(f"{where}: {table} field 'model'/'preset': {exc}") from None
    if entry.kind != kind:
        raise BenchmarkError(f"{where}: {table} field 'model': '{spec.model}' is a {entry.kind}, expected a {kind}")
    if kind == "regressor":
        try:
            losses.get_loss(spec.loss)
        except XIONetSimError as exc:
            raise BenchmarkError(f"{where}: {table} field 'loss': {exc}") from None
        if spec.loss in losses.NEEDS_COVARIANCE and not entry.has_covariance:
            raise BenchmarkError(f"{where}: {table} field 'loss' is '{spec.loss}' but model '{spec.model}' has no "
                                 "covariance head (use 'mse')")
        try:
            losses.check_loss_params(spec.loss, spec.loss_params)
        except XIONetSimError as exc:
            raise BenchmarkError(f"{where}: {table} {exc}") from None
    _check_overrides(where, f"{table} field 'overrides'", spec.model, spec.overrides)


def _check_overrides(where: str, what: str, model: str, overrides: dict) -> None:
    if not overrides:
        return
    from ..models import registry

    try:
        params = inspect.signature(registry.get(model).factory).parameters
    except (TypeError, ValueError):
        return  # a factory without a signature: the trainer will tell
    if any(p.kind is p.VAR_KEYWORD for p in params.values()):
        return
    unknown = sorted(set(overrides) - set(params))
    if unknown:
        raise BenchmarkError(f"{where}: {what}: model '{model}' takes no argument(s) {unknown}; "
                             f"it takes {sorted(params)}")


def _check_sim(where: str, ds: SimDataset) -> None:
    from ..sim.generate import GenerateConfig, check_config

    cfg = GenerateConfig(platform=ds.platform, sequences=ds.sequences, duration=ds.duration, imu=ds.imu, seed=ds.seed,
                         options=dict(ds.options), splits=tuple(ds.splits), out="<suite>")
    try:
        check_config(cfg)
    except XIONetSimError as exc:
        raise BenchmarkError(f"{where}: [[sim]] '{ds.name}': {exc}") from None


def _check_real(where: str, rd: RealDataset) -> None:
    from ..data import formats

    if rd.format not in formats.names():
        raise BenchmarkError(f"{where}: [[real]] '{rd.name}' field 'format': unknown format {rd.format!r}; "
                             f"known: {', '.join(formats.names())}")
    if rd.role not in ("test", "train"):
        raise BenchmarkError(f"{where}: [[real]] '{rd.name}' field 'role' is {rd.role!r}, expected 'test' or 'train'")


def _check_training(where: str, t: Training) -> None:
    from ..train.config import TrainConfig

    if t.device not in ("auto", "cpu", "cuda"):
        raise BenchmarkError(f"{where}: [training] field 'device' is {t.device!r}, expected auto, cpu or cuda")
    bad = [n for n in ("gyro_bias_sigma", "accel_bias_sigma", "gravity_tilt_deg") if not getattr(t, n) >= 0]
    if bad:
        raise BenchmarkError(f"{where}: [training] field '{bad[0]}' is {getattr(t, bad[0])!r}, expected >= 0")
    unknown = [p for p in t.random_yaw_platforms if p not in PLATFORMS]
    if unknown:
        raise BenchmarkError(f"{where}: [training] field 'random_yaw_platforms' names {unknown[0]!r}, "
                             f"expected platform labels from {list(PLATFORMS)}")
    try:
        TrainConfig(**t.train_kwargs())
    except XIONetSimError as exc:
        raise BenchmarkError(f"{where}: [training]: {str(exc).replace('train config: ', '')}") from None


def _check_ekf(where: str, ekf: dict) -> None:
    from ..config import from_dict
    from ..filter.ekf import EkfConfig

    try:
        from_dict(EkfConfig, dict(ekf), f"{where}: [ekf]")
    except XIONetSimError as exc:
        raise BenchmarkError(str(exc)) from None


def find_suite(name_or_path: str) -> Path:
    """A suite file by path, or by name in ``benchmarks/suites``."""
    p = Path(name_or_path)
    if p.suffix == ".toml" and p.is_file():
        return p
    candidate = SUITE_DIR / f"{name_or_path}.toml"
    if candidate.is_file():
        return candidate
    known = sorted(q.stem for q in SUITE_DIR.glob("*.toml"))
    raise BenchmarkError(f"{name_or_path}: no such suite file or suite name; known suites: {', '.join(known)}")


def load_suite(name_or_path: str) -> Suite:
    """Find, parse and validate a suite (errors name the file)."""
    path = find_suite(name_or_path)
    try:
        return load_toml(Suite, path)
    except BenchmarkError as exc:
        raise BenchmarkError(f"{path}: {exc}") from None

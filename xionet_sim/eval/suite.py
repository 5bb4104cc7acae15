"""Benchmark suite definitions: what to generate or read, what to train, what to score.

A suite is a TOML file (``benchmarks/suites/*.toml``) parsed into :class:`Suite`. Every field has
its default here, documented once; unknown keys are errors naming the file and the field.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from ..config import load_toml
from ..errors import BenchmarkError

REPO_ROOT = Path(__file__).resolve().parents[2]
SUITE_DIR = REPO_ROOT / "benchmarks" / "suites"
SHARED_TYREX = REPO_ROOT.parent / "shared" / "realdata" / "tyrex"


@dataclass
class SimDataset:
    """A simulated set made with ``xionet-sim generate``.

    Attributes:
        name: label in tables.
        platform: simulator name: ``pedestrian``, ``go2``, ``anymal``.
        sequences: number of sequences (split 70/15/15 by the generator).
        duration: seconds per sequence.
        imu: IMU preset (``phone``, ``mems``, ``tactical``, ``ideal``).
        seed: generator seed.
        options: simulator options (scenario family, terrain, ...).
    """

    name: str
    platform: str
    sequences: int = 10
    duration: float = 120.0
    imu: str = "mems"
    seed: int = 0
    options: dict = field(default_factory=dict)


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
        lr: Adam learning rate (paper 1e-4; the quick CPU suite uses a larger one to converge
            within its budget, and says so in its report).
        stride: window stride in samples for training windows.
        patience: early-stopping patience in epochs (0: off; the best validation checkpoint is kept either way).
        num_workers: DataLoader workers.
        random_yaw: random-yaw augmentation.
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
    device: str = "auto"


@dataclass
class ModelSpec:
    """One network to train: a registry name, a preset, overrides and a loss."""

    model: str
    preset: str = "cpu"
    loss: str = "huber_gaussian"
    label: str = ""
    overrides: dict = field(default_factory=dict)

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
        max_test_sequences: cap per dataset on sequences scored (0 = all).
        oracle_ladder: score the rungs below the pipeline on every test sequence (the filter on
            true displacements of the IMU and of the target, the network with the true
            attitude, the network with the pipeline's attitude) so that the report can say
            where the error comes from. On by default: a number without it says nothing.
    """

    main_table: bool = True
    oracle_ladder: bool = True
    classification: bool = True
    ablations: list[str] = field(default_factory=list)
    loss_coverage: bool = False
    joint_model: bool = False
    cross_platform: bool = False
    sim_to_real: bool = False
    max_test_sequences: int = 0


@dataclass
class Suite:
    """A whole benchmark: data, models, budget, filter settings and experiments.

    Attributes:
        name, description: shown in the report.
        seed: seed of every trainer (datasets carry their own).
        sim: simulated datasets.
        real: real datasets.
        classifier_preset: preset of the platform classifier.
        expert: the X-IONet expert (one trained per platform).
        baselines: single models trained on all platforms together, scored with the same EKF.
        training: the shared training budget.
        ekf: overrides of :class:`~xionet_sim.filter.ekf.EkfConfig` fields.
        experiments: which experiments run.
        rte_window_s: RTE window (the paper: 60 s).
    """

    name: str
    description: str = ""
    seed: int = 0
    sim: list[SimDataset] = field(default_factory=list)
    real: list[RealDataset] = field(default_factory=list)
    classifier_preset: str = "cpu"
    expert: ModelSpec = field(default_factory=lambda: ModelSpec("xionet"))
    baselines: list[ModelSpec] = field(default_factory=list)
    training: Training = field(default_factory=Training)
    ekf: dict = field(default_factory=dict)
    experiments: Experiments = field(default_factory=Experiments)
    rte_window_s: float = 60.0

    def __post_init__(self):
        known = {"no_dual", "no_hier", "no_ekf", "mse"}
        bad = sorted(set(self.experiments.ablations) - known)
        if bad:
            raise BenchmarkError(f"suite {self.name}: unknown ablation(s) {bad}; known: {sorted(known)}")
        if not self.sim and not self.real:
            raise BenchmarkError(f"suite {self.name}: no datasets")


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
    return load_toml(Suite, find_suite(name_or_path))

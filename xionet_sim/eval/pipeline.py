"""The inference pipelines a benchmark scores.

* :func:`run_ekf` — the paper's pipeline: IMU stream -> EKF propagation -> window rotated by the
  EKF's own attitude -> (classifier -> routed expert | a single model) -> displacement +
  covariance -> EKF update -> trajectory.
* :func:`run_network_only` — the "w/o EKF" ablation: non-overlapping windows rotated by an
  attitude that is not ground truth at test time (the device's own orientation estimate where the
  sequence has one), displacements integrated head to tail.

Measurement sources wrap torch models behind the filter's numpy
:class:`~xionet_sim.filter.runner.MeasurementSource` protocol, so the filter never sees torch.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np
import torch

from .. import frames
from ..data import windows
from ..data.sequence import ImuSequence
from ..errors import BenchmarkError
from ..filter.ekf import EkfConfig
from ..filter.runner import FilterJob, FilterResult, GroundTruthSource, InitialState, run_filter, run_filters
from ..models.classifier import Router, RoutingMemory


def _as_tensor(x: np.ndarray, device: str) -> torch.Tensor:
    return torch.from_numpy(np.ascontiguousarray(x, dtype=np.float32)).to(device)


def _covariance_of(out: dict, fixed_cov: np.ndarray | None, k: int = 0) -> np.ndarray:
    if "cov" in out:
        return out["cov"][k].detach().cpu().double().numpy()
    if fixed_cov is None:
        raise BenchmarkError("model has no covariance head and no fixed covariance was calibrated for it")
    return fixed_cov


@dataclass
class ModelSource:
    """One network feeding the EKF (a baseline, or an expert used without the router).

    ``fixed_cov`` stands in for the covariance of models without an uncertainty head; it is
    calibrated on validation windows (see ``models.baselines.calibration``).
    """

    model: torch.nn.Module
    fixed_cov: np.ndarray | None = None
    device: str = "cpu"

    def __post_init__(self):
        self.model.eval()

    @torch.no_grad()
    def measure(self, x: np.ndarray, i: int, j: int):
        out = self.model(_as_tensor(x[None], self.device))
        return out["disp"][0].double().cpu().numpy(), _covariance_of(out, self.fixed_cov)


@dataclass
class RoutedSource:
    """X-IONet: the classifier picks a platform per window, that platform's expert measures
    (:class:`~xionet_sim.models.classifier.Router` does the routing).

    Every decision is recorded (``decisions``: window start, platform index, confidence) so a
    benchmark can report classification accuracy on exactly the windows the filter used. A
    window with no gait keeps the stream's last platform (:class:`~xionet_sim.models.classifier.RoutingMemory`).
    """

    classifier: torch.nn.Module
    experts: dict[str, torch.nn.Module]
    platforms: list[str]
    fixed_covs: dict[str, np.ndarray] = field(default_factory=dict)
    device: str = "cpu"
    decisions: list[tuple[int, int, float]] = field(default_factory=list)
    memory: RoutingMemory = field(default_factory=RoutingMemory)

    def __post_init__(self):
        self.router = Router(self.classifier, self.experts, self.platforms).eval()

    @torch.no_grad()
    def measure(self, x: np.ndarray, i: int, j: int):
        xt = _as_tensor(x[None], self.device)
        index, confidence, _ = self.router.route(xt)
        k = self.memory.decide(x, int(index[0]), i)
        self.decisions.append((i, k, float(confidence[0])))
        out = self.experts[self.platforms[k]](xt)
        return out["disp"][0].double().cpu().numpy(), _covariance_of(out, self.fixed_covs.get(self.platforms[k]))


@dataclass
class TrajectoryResult:
    """An estimated trajectory on the sequence's samples, with what produced it."""

    name: str
    t: np.ndarray
    p_est: np.ndarray
    p_gt: np.ndarray
    valid: np.ndarray
    extra: dict = field(default_factory=dict)


def initial_state(seq: ImuSequence, index: int = 0) -> InitialState:
    """Filter initialisation from ground truth (the benchmarks' choice, as in TLIO's evaluation):
    attitude of the IMU, position and velocity of the odometry target at ``index``."""
    p = seq.target_p
    v = np.gradient(p, seq.t, axis=0)
    return InitialState.from_ground_truth(seq.t, p, seq.gt_q, v, index=index)


def imu_preset_of(seq: ImuSequence) -> str:
    """The IMU preset whose error figures describe ``seq``'s sensor: the simulator's own preset
    (the pedestrian's ``meta["imu"]``, a phone drawn from a fleet included; the quadruped's
    ``meta["imu_preset"]``), else the real device's entry in ``filter.priors.DEVICE_PRESETS``
    (Tyrex's ``meta["phone"]``, a robot name), else the generic consumer MEMS."""
    from ..filter.priors import DEVICE_PRESETS
    from ..sim.imu import ERROR_FREE_PREFIX, PRESETS

    m = seq.meta
    simulated = bool(m.get("simulator")) or "simulator" in seq.source  # the simulators' own marks
    for key in ("imu", "imu_preset"):
        name = str(m.get(key, "")).lower().removeprefix(ERROR_FREE_PREFIX)  # a twin: its preset's figures
        if simulated and name in PRESETS:
            return name
    for key in ("phone", "robot", "device"):
        name = str(m.get(key) or "").lower().replace(" ", "")
        for device, preset in DEVICE_PRESETS.items():
            if device in name:
                return preset
    return DEVICE_PRESETS["generic"]


def ekf_config_for(seq: ImuSequence, overrides: dict | None = None, where: str = "[ekf]") -> EkfConfig:
    """The EKF settings for ``seq``: priors derived from its IMU (:func:`imu_preset_of`,
    ``filter.priors.config_for_imu``), then ``overrides`` (a suite's ``[ekf]`` table) on top."""
    from ..config import from_dict, to_dict
    from ..filter.priors import config_for_imu
    from ..sim.imu import get_preset

    derived = to_dict(config_for_imu(get_preset(imu_preset_of(seq))))
    if seq.body_p is not None:  # the odometry target is not the IMU: the lever enters every measurement
        derived["meas_cov_add"] = LEVER_VAR_M2
    return from_dict(EkfConfig, {**derived, **dict(overrides or {})}, where)


LEVER_VAR_M2 = 0.01
"""Per-axis variance (m^2) added to measurements of a target that is not the IMU (a person's
body vs the phone): the phone-minus-body displacement over 1 s has a standard deviation of
0.06-0.17 m per axis on simulated walks. Without it the filter, fed the body's TRUE
displacements (oracle rung b), diverged on 4 of 4 simulated 120 s pedestrian sequences (2 of
3, seeds 1000-1002, once the gyro-bias prior was capped); with it none diverged.

Why the body stays the measured point (issue 12 item 5; ``benchmarks/bench_pedestrian_target.py``,
5 placements x 3 seeds x 120 s): with an error-free IMU, feeding the body's displacement costs
0.14-3.35 m ATE (median 0.51) while feeding the phone's and scoring on the body carries the
phone-body offset, 0.35-0.63 m RMS, into every number (median 0.54); with the phone preset both
are 0.6-30 m and within 10 % of each other on most sequences: the sensor's gyro errors, not the
measurement model, decide. A lever state is the fix once the sensor's share is down."""


@dataclass
class EkfSetup:
    """What :func:`run_ekf` runs the filter on: the sequence from its first valid sample, the
    filter settings and the initial state (``static_start``: a still first second set the
    gyro bias)."""

    part: ImuSequence
    config: EkfConfig
    init: InitialState
    static_start: bool


def ekf_setup(seq: ImuSequence, config: EkfConfig | None = None, static_bias: bool = True,
              target: str = "target") -> EkfSetup:
    """The benchmark's filter start on ``seq`` (see :func:`run_ekf`), shared with the online
    odometer so that both start the same way."""
    from ..filter.priors import static_start_gyro_bias

    if seq.target_p is None or seq.gt_q is None:
        raise BenchmarkError(f"{seq.name}: the EKF benchmark needs ground-truth position and orientation")
    start = int(np.flatnonzero(seq.valid)[0])
    part = seq.slice(start, len(seq)) if start else seq
    config = config or ekf_config_for(seq)
    if target == "imu":
        init = InitialState.from_ground_truth(part.t, part.gt_p, part.gt_q, part.gt_v)
    else:
        init = initial_state(part)
    still = static_start_gyro_bias(part.gyro, part.accel, part.rate_hz) if static_bias else None
    if still is not None:
        init.b_g, sigma = still
        config = dataclasses.replace(config, init_sigma_gyro_bias=min(config.init_sigma_gyro_bias, sigma))
    return EkfSetup(part, config, init, still is not None)


def run_ekf(seq: ImuSequence, source, config: EkfConfig | None = None, static_bias: bool = True,
            target: str = "target") -> tuple[TrajectoryResult, FilterResult]:
    """The full pipeline on one sequence; the network input is built from the filter's attitude.

    ``config`` defaults to :func:`ekf_config_for`. With ``static_bias`` a still start (the first
    second; ``filter.priors.static_start_gyro_bias``) initialises the gyro bias and its sigma.
    ``target="imu"`` initialises and scores the IMU's own trajectory (the oracle rung that asks
    whether the filter can follow its own sensor) instead of the odometry target.
    """
    setup = ekf_setup(seq, config, static_bias, target)
    part = setup.part
    result = run_filter(part.t, part.gyro, part.accel, source, setup.config, setup.init)
    return _trajectory(seq, setup, result, target), result


def _trajectory(seq: ImuSequence, setup: EkfSetup, result: FilterResult, target: str) -> TrajectoryResult:
    part = setup.part
    p_ref = part.gt_p if target == "imu" else part.target_p
    return TrajectoryResult(seq.name, part.t, np.asarray(result.p), p_ref, part.valid,
                            {"stats": result.stats, "static_start": setup.static_start})


def run_ekf_many(seqs: list[ImuSequence], sources: list, configs: list[EkfConfig | None],
                 static_bias: bool = True) -> list[tuple[TrajectoryResult, FilterResult]]:
    """:func:`run_ekf` on several sequences at once (``filter.runner.run_filters``): when the
    sources share one set of networks (``eval.online.RoutedModels`` over the same models) each
    round of updates runs them on one batch of windows, else each source measures its own.
    A sequence's result equals its :func:`run_ekf` run up to the networks' float rounding at
    another batch size."""
    setups = [ekf_setup(seq, config, static_bias) for seq, config in zip(seqs, configs, strict=True)]
    jobs = [FilterJob(s.part.t, s.part.gyro, s.part.accel, src, s.config, s.init) for s, src in zip(setups, sources)]
    together = getattr(sources[0], "together", None) if sources else None
    results = run_filters(jobs, together(sources) if together else None)
    return [(_trajectory(seq, setup, res, "target"), res) for seq, setup, res in zip(seqs, setups, results)]


ORACLE_NOISE_M = 0.01
"""Per-axis 1-sigma of the noise on the oracle rungs' ground-truth displacements (1 cm)."""


def run_oracle(seq: ImuSequence, config: EkfConfig | None = None, target: str = "imu",
               seed: int = 0) -> tuple[TrajectoryResult, FilterResult]:
    """Oracle rungs (a) and (b): the filter fed ground-truth displacements (1 cm noise) of the
    IMU itself (scored on the IMU's trajectory) or of the odometry target. ``config`` defaults
    to :func:`ekf_config_for`; its measurement scale is set to 1 (the noise is known and
    independent)."""
    p = seq.gt_p if target == "imu" else seq.target_p
    source = GroundTruthSource(p, noise_sigma=ORACLE_NOISE_M, seed=seed, q=seq.gt_q)
    config = dataclasses.replace(config or ekf_config_for(seq), meas_cov_scale=1.0)
    return run_ekf(seq, source, config, target=target)


def attitude_without_ground_truth(seq: ImuSequence) -> tuple[np.ndarray, str]:
    """World-from-sensor attitude for the network-only variant and where it came from."""
    if seq.device_q is not None and np.isfinite(seq.device_q).all():
        # the device estimate has its own heading origin, a rotation about world z on the world
        # side: remove it with the heading of the world-side error rotation at the first valid
        # sample (RoNIN's start calibration), as an EKF initialised from ground truth would.
        # A difference of two headings would be wrong wherever the heading is ill-conditioned.
        R_dev = frames.quat_to_rotmat(seq.device_q)
        if seq.gt_q is not None:
            k = int(np.flatnonzero(seq.valid)[0])
            R_err = frames.quat_to_rotmat(seq.gt_q[k]) @ R_dev[k].T
            R_dev = frames.yaw_rotation(frames.heading_of(R_err)) @ R_dev
        return R_dev, "device"
    if seq.gt_q is None:
        raise BenchmarkError(f"{seq.name}: no attitude source (neither device_q nor gt_q)")
    return frames.quat_to_rotmat(seq.gt_q), "ground_truth"


def network_only_windows(seq: ImuSequence, attitude=None) -> tuple[np.ndarray, np.ndarray, np.ndarray, str]:
    """Non-overlapping windows from the first valid sample, rotated by a non-ground-truth attitude.

    Returns ``(starts (M,), X (M, 6, W), R_yaw (M, 3, 3), attitude source)``; ``attitude`` is an
    optional callable ``seq -> (N, 3, 3)`` for an estimator with its own attitude.
    """
    W = windows.WINDOW
    if attitude is None:
        R_ws, att_source = attitude_without_ground_truth(seq)
    else:
        R_ws, att_source = attitude(seq), "estimator"
    start = int(np.flatnonzero(seq.valid)[0])
    starts = np.arange(start, len(seq) - W, W)
    X = np.zeros((len(starts), 6, W), np.float32)
    R_yaw = np.zeros((len(starts), 3, 3))
    for k, i in enumerate(starts):
        X[k], R_yaw[k] = windows.network_frame(seq.gyro[i : i + W], seq.accel[i : i + W], R_ws[i : i + W])
    return starts, X, R_yaw, att_source


def integrate_displacements(seq: ImuSequence, starts: np.ndarray, disp: np.ndarray, R_yaw: np.ndarray,
                            extra: dict | None = None) -> TrajectoryResult:
    """Chain window displacements (network frame) into positions from the ground-truth start,
    linearly interpolated onto every sample up to the last window's end."""
    W = windows.WINDOW
    start = int(starts[0]) if len(starts) else int(np.flatnonzero(seq.valid)[0])
    world = np.einsum("kab,kb->ka", R_yaw[: len(disp)], disp) if len(disp) else np.zeros((0, 3))
    p0 = seq.target_p[start]
    knots = np.vstack([p0, p0 + np.cumsum(world, axis=0)])
    idx = np.concatenate([[start], starts[: len(disp)] + W]).astype(int)
    end = int(idx[-1]) + 1
    t = seq.t[start:end]
    p_est = np.stack([np.interp(t, seq.t[idx], knots[:, d]) for d in range(3)], axis=1)
    return TrajectoryResult(seq.name, t, p_est, seq.target_p[start:end], seq.valid[start:end], dict(extra or {}))


def standing_still(seq: ImuSequence) -> TrajectoryResult:
    """The estimate of a method that never moves: the odometry target's start position on every
    sample from the first with ground truth. The floor any odometry must beat: on a walk bounded
    by a room (Tyrex's 4.5 m motion-capture area) its ATE and RTE are small, and a method above
    them tracks worse than not moving at all."""
    valid = np.flatnonzero(seq.valid)
    if not len(valid):
        raise BenchmarkError(f"{seq.name}: no sample with ground truth to stand still at")
    start = int(valid[0])
    p = seq.target_p
    return TrajectoryResult(seq.name, seq.t[start:], np.repeat(p[start : start + 1], len(seq.t) - start, axis=0),
                            p[start:], seq.valid[start:], {"reference": "standing still"})


def window_errors(seq: ImuSequence, starts: np.ndarray, disp: np.ndarray, R_yaw: np.ndarray) -> dict:
    """Per-window scores of network-only displacements (network frame) against the target's true
    displacement over the same windows, on windows whose two ends have ground truth: the mean
    error (m) and the mean true displacement (m), which is what standing still would err by.
    Unlike ATE neither is bounded by the size of the room a walk stays in."""
    W = windows.WINDOW
    starts = np.asarray(starts[: len(disp)], dtype=int)
    ok = seq.valid[starts] & seq.valid[starts + W] & np.isfinite(disp).all(axis=1)
    p = seq.target_p
    true = np.einsum("kba,kb->ka", R_yaw[: len(disp)], p[starts + W] - p[starts])  # R_yaw^T (p_end - p_start)
    if not ok.any():
        return {"window_error_m": float("nan"), "window_motion_m": float("nan"), "windows_scored": 0}
    return {"window_error_m": float(np.linalg.norm(disp[ok] - true[ok], axis=1).mean()),
            "window_motion_m": float(np.linalg.norm(true[ok], axis=1).mean()), "windows_scored": int(ok.sum())}


@torch.no_grad()
def predict_displacements(X: np.ndarray, model: torch.nn.Module, device: str = "cpu", batch: int = 256) -> np.ndarray:
    """Network displacements for windows ``X`` from a model or a :class:`Router`."""
    model.eval()
    disp = np.zeros((len(X), 3))
    for b in range(0, len(X), batch):
        disp[b : b + batch] = model(_as_tensor(X[b : b + batch], device))["disp"].double().cpu().numpy()
    return disp


def run_network_only(seq: ImuSequence, model: torch.nn.Module, device: str = "cpu") -> TrajectoryResult:
    """The "w/o EKF" variant: integrated network displacements (a model or a :class:`Router`),
    attitude from the device."""
    starts, X, R_yaw, att_source = network_only_windows(seq)
    disp = predict_displacements(X, model, device)
    return integrate_displacements(seq, starts, disp, R_yaw, {"attitude": att_source})

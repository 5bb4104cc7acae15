"""Online odometry: the benchmark's pipeline (:func:`.pipeline.run_ekf` with
:class:`.pipeline.RoutedSource` or :class:`.pipeline.ModelSource`) one IMU sample at a time.

:class:`Odometer` takes samples as they arrive (200 Hz) and returns the filter's estimate at
each block end (pose, velocity, biases, covariance; after the block's update when it had one).
The filter is :class:`~xionet_sim.filter.runner.OnlineFilter`, the offline block loop driven
sample by sample, and the network input is built, as offline, from the FILTER'S OWN attitude
(the window rotated into the gravity-aligned frame with the heading of the filter at the
window's first sample; never ground truth). With the torch backend the models see the same
float32 window and run the same operations as the offline sources, so the trajectory is the
offline one to the bit; the ONNX backend (onnxruntime) agrees with torch to float tolerance.

It lives in ``eval/`` because it composes what ``eval/`` composes: checkpoints (``train/``),
networks (``models/``) and the filter (``filter/``, numpy only, which therefore cannot hold it).

Model directories :func:`load_run` reads:

* a benchmark run (``results.json`` from :func:`.benchmark.run_suite`): its ``classifier`` and
  ``expert/<platform>`` checkpoints (``cache/train/<key>/best.pt``), and the fixed covariances
  the harness calibrated for experts without an uncertainty head (that stage's ``done.json``);
* a ``xionet-sim train`` run directory (``best.pt``): one regressor, no routing;
* an ONNX export (:data:`MANIFEST`, written by :func:`export_onnx`).
"""

from __future__ import annotations

import io
import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from ..data import windows
from ..data.store import atomic_path, write_json_atomic
from ..errors import ModelError
from ..filter.ekf import EkfConfig
from ..filter.runner import STATIC_SAMPLES, Estimate, FilterResult, InitialState, OnlineFilter
from ..models.classifier import RoutingMemory

BACKENDS = ("torch", "onnx")
MANIFEST = "onnx.json"
"""The file that describes an ONNX export (platforms, model files, fixed covariances)."""
ONNX_OPSET = 17
ATTITUDE_SOURCE = "ekf"
"""Where the network window's attitude comes from, online as offline: the filter's own."""


@dataclass
class RunModels:
    """The networks of a run: an optional classifier and one expert per platform (label order)."""

    platforms: list[str]
    experts: dict[str, torch.nn.Module]
    classifier: torch.nn.Module | None = None
    fixed_covs: dict[str, np.ndarray] = field(default_factory=dict)
    origin: str = ""


def _read_json(path: Path, what: str) -> dict:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise ModelError(f"{path}: not a readable {what} ({exc})") from None


def load_run(path: str | Path, device: str = "cpu") -> RunModels:
    """The torch models of a benchmark run directory or of a ``train`` run directory."""
    from ..train.checkpoint import load_checkpoint

    path = Path(path)
    if (path / "results.json").is_file():
        results = _read_json(path / "results.json", "benchmark results file")
        models, platforms = results.get("models", {}), list(results.get("platforms") or [])
        missing = [f"expert/{p}" for p in platforms if f"expert/{p}" not in models]
        if not platforms or missing:
            raise ModelError(f"{path / 'results.json'}: field 'models' lacks {missing or 'platforms'}; "
                             "expected a classifier and one 'expert/<platform>' per platform")

        def load(label):
            ck = path / models[label]["checkpoint"]
            model, meta = load_checkpoint(ck, device)
            done = ck.parent / "done.json"
            fixed = _read_json(done, "stage record").get("fixed_cov") if done.is_file() else None
            return model, meta, None if fixed is None else np.asarray(fixed, dtype=float)

        experts, fixed_covs = {}, {}
        for p in platforms:
            experts[p], _, fixed = load(f"expert/{p}")
            if fixed is not None:
                fixed_covs[p] = fixed
        classifier = None
        if len(platforms) > 1:
            if "classifier" not in models:
                raise ModelError(f"{path / 'results.json'}: field 'models' has no 'classifier' for platforms {platforms}")
            classifier, meta, _ = load("classifier")
            if list(meta.get("platforms") or platforms) != platforms:
                raise ModelError(f"{path}: the classifier's field 'platforms' {meta.get('platforms')} differs from "
                                 f"the run's {platforms}")
        return RunModels(platforms, experts, classifier, fixed_covs, f"benchmark run {path}")
    if (path / "best.pt").is_file():
        model, meta = load_checkpoint(path / "best.pt", device)
        if meta.get("kind") == "classifier":
            raise ModelError(f"{path / 'best.pt'}: field 'kind' is 'classifier'; the odometer needs a regressor "
                             "(an expert or a baseline) or a benchmark run with classifier and experts")
        platforms = list(meta.get("platforms") or ["model"])
        name = platforms[0] if len(platforms) == 1 else str(meta.get("model", "model"))
        return RunModels([name], {name: model}, None, {}, f"train run {path}")
    raise ModelError(f"{path}: neither a benchmark run (results.json) nor a train run (best.pt)"
                     + (f" nor an ONNX export ({MANIFEST})" if not (path / MANIFEST).is_file() else
                        f"; it is an ONNX export ({MANIFEST}): use the onnx backend"))


# ------------------------------------------------------------------------------ backends
class _ExpertOutputs(torch.nn.Module):
    """An expert as ONNX sees it: ``x [B, 6, W] -> (disp [B, 3], cov [B, 3, 3])``."""

    def __init__(self, model: torch.nn.Module):
        super().__init__()
        self.model = model

    def forward(self, x):
        out = self.model(x)
        return out["disp"], out["cov"]


class TorchModels:
    """The run's models in torch, for one window at a time: the window is copied into one
    preallocated input tensor, inference mode, no autograd bookkeeping. The operations are
    those of :class:`~xionet_sim.models.classifier.Router` on a batch of one, so the results
    are the offline sources' to the bit."""

    backend = "torch"

    def __init__(self, run: RunModels, threads: int | None = None):
        if threads:
            torch.set_num_threads(int(threads))
        self.run = run
        self.classifier = None if run.classifier is None else run.classifier.eval()
        self.experts = [run.experts[p].eval() for p in run.platforms]
        self._x = np.empty((1, 6, windows.WINDOW), dtype=np.float32)
        self._xt = torch.from_numpy(self._x)
        self._has_cov: list[bool | None] = [None] * len(self.experts)

    def load(self, x: np.ndarray) -> None:
        if x.shape != self._x.shape[1:]:
            self._x = np.empty((1, *x.shape), dtype=np.float32)
            self._xt = torch.from_numpy(self._x)
        self._x[0] = x

    def route(self) -> tuple[int, float]:
        """Platform index and softmax confidence of the loaded window."""
        with torch.inference_mode():
            probs = torch.softmax(self.classifier(self._xt), dim=-1)
            confidence, index = probs.max(dim=-1)
        return int(index[0]), float(confidence[0])

    def expert(self, k: int) -> tuple[np.ndarray, np.ndarray | None]:
        """Displacement (3,) and covariance (3, 3) (None without a head) of expert ``k``."""
        with torch.inference_mode():
            out = self.experts[k](self._xt)
        cov = out.get("cov")
        return out["disp"][0].double().numpy(), None if cov is None else cov[0].double().numpy()

    def route_many(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Platform indices and confidences of a batch ``X [n, 6, W]`` (one call)."""
        with torch.inference_mode():
            probs = torch.softmax(self.classifier(torch.from_numpy(X)), dim=-1)
            confidence, index = probs.max(dim=-1)
        return index.numpy(), confidence.numpy()

    def expert_many(self, k: int, X: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        """Expert ``k`` on a batch: displacements (n, 3), covariances (n, 3, 3) or None."""
        with torch.inference_mode():
            out = self.experts[k](torch.from_numpy(X))
        cov = out.get("cov")
        return out["disp"].double().numpy(), None if cov is None else cov.double().numpy()


class OnnxModels:
    """The same models through onnxruntime (one intra-op thread by default), inputs and outputs
    bound once to preallocated numpy buffers (IOBinding)."""

    backend = "onnx"

    def __init__(self, platforms: list[str], experts: list, classifier=None, fixed_covs=None, threads: int = 1,
                 origin: str = "", heads: list[bool] | None = None, dynamic=None):
        ort = _onnxruntime()
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = int(threads or 1)
        opts.inter_op_num_threads = 1
        opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
        opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL

        def session(model):
            return ort.InferenceSession(model, sess_options=opts, providers=["CPUExecutionProvider"])

        self._session = session
        # batches: these graphs when their batch axis is dynamic, else ``dynamic()``'s
        # (classifier, experts) graphs, made on the first batch; else one window at a time
        self._dynamic_graphs, self._batch_sessions = dynamic, None
        self.platforms = list(platforms)
        self.fixed_covs = dict(fixed_covs or {})
        self.origin = origin
        self.heads = list(heads) if heads is not None else [p not in self.fixed_covs for p in self.platforms]
        self._x = np.empty((1, 6, windows.WINDOW), dtype=np.float32)
        self.classifier = None if classifier is None else session(classifier)
        self.experts = [session(e) for e in experts]
        self._logits = None if classifier is None else np.empty((1, len(platforms)), dtype=np.float32)
        self._disp = np.empty((1, 3), dtype=np.float32)
        self._cov = np.empty((1, 3, 3), dtype=np.float32)
        self._bindings = {}
        self._bind()

    def _bind(self) -> None:
        ort = _onnxruntime()
        x = ort.OrtValue.ortvalue_from_numpy(self._x)
        if self.classifier is not None:
            b = self.classifier.io_binding()
            b.bind_ortvalue_input("x", x)
            b.bind_ortvalue_output("logits", ort.OrtValue.ortvalue_from_numpy(self._logits))
            self._bindings["classifier"] = b
        for k, s in enumerate(self.experts):
            b = s.io_binding()
            b.bind_ortvalue_input("x", x)
            b.bind_ortvalue_output("disp", ort.OrtValue.ortvalue_from_numpy(self._disp))
            b.bind_ortvalue_output("cov", ort.OrtValue.ortvalue_from_numpy(self._cov))
            self._bindings[k] = b

    @classmethod
    def from_export(cls, path: str | Path, threads: int = 1) -> OnnxModels:
        path = Path(path)
        man = _read_json(path / MANIFEST, "ONNX export manifest")
        try:
            platforms = list(man["platforms"])
            experts = [str(path / man["experts"][p]) for p in platforms]
        except (KeyError, TypeError) as exc:
            raise ModelError(f"{path / MANIFEST}: field {exc} missing; expected 'platforms' and 'experts'") from None
        clf = man.get("classifier")
        fixed = {p: np.asarray(c, dtype=float) for p, c in (man.get("fixed_covs") or {}).items()}
        heads = [bool((man.get("covariance_head") or {}).get(p, p not in fixed)) for p in platforms]
        return cls(platforms, experts, None if clf is None else str(path / clf), fixed, threads, f"ONNX export {path}",
                   heads)

    @property
    def batch_sessions(self) -> tuple | None:
        """``(classifier, experts)`` sessions that take any batch size, or None (see __init__)."""
        if self._batch_sessions is None:
            dims = [s.get_inputs()[0].shape[0] for s in self.experts]
            if not any(d == 1 for d in dims):
                self._batch_sessions = (self.classifier, self.experts)
            elif self._dynamic_graphs is not None:
                clf, experts = self._dynamic_graphs()
                self._batch_sessions = (None if clf is None else self._session(clf),
                                        [self._session(e) for e in experts])
            else:
                self._batch_sessions = ()
        return self._batch_sessions or None

    @classmethod
    def from_run(cls, run: RunModels, threads: int = 1) -> OnnxModels:
        """Export ``run`` in memory (batch 1; dynamic-batch graphs on the first batch) and load it
        (no files written)."""
        clf, experts = _export_bytes(run, batch=1)
        heads = covariance_heads(run)

        def dynamic():
            clf, experts = _export_bytes(run)
            return clf, [experts[p] for p in run.platforms]

        return cls(run.platforms, [experts[p] for p in run.platforms], clf, run.fixed_covs, threads, run.origin,
                   [heads[p] for p in run.platforms], dynamic)

    @classmethod
    def from_graphs(cls, run: RunModels, graphs: dict, threads: int = 1) -> OnnxModels:
        """Load the graphs of :func:`export_graphs` (``run`` gives the platforms and covariances)."""
        one, dyn = graphs["batch1"], graphs["dynamic"]
        return cls(run.platforms, [one[1][p] for p in run.platforms], one[0], run.fixed_covs, threads, run.origin,
                   [graphs["heads"][p] for p in run.platforms], lambda: (dyn[0], [dyn[1][p] for p in run.platforms]))

    def load(self, x: np.ndarray) -> None:
        self._x[0] = x

    def route(self) -> tuple[int, float]:
        self.classifier.run_with_iobinding(self._bindings["classifier"])
        z = self._logits[0]
        e = np.exp(z - z.max())
        probs = e / e.sum()
        k = int(np.argmax(probs))
        return k, float(probs[k])

    def expert(self, k: int) -> tuple[np.ndarray, np.ndarray | None]:
        self.experts[k].run_with_iobinding(self._bindings[k])
        return self._disp[0].astype(float), self._cov[0].astype(float) if self.heads[k] else None

    def route_many(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Platform indices and confidences of a batch ``X [n, 6, W]``."""
        sessions = self.batch_sessions
        if sessions is None:
            picks = []
            for x in X:
                self.load(x)
                picks.append(self.route())
            return np.array([k for k, _ in picks]), np.array([c for _, c in picks])
        z = sessions[0].run(["logits"], {"x": X})[0]
        e = np.exp(z - z.max(axis=1, keepdims=True))
        probs = e / e.sum(axis=1, keepdims=True)
        index = np.argmax(probs, axis=1)
        return index, probs[np.arange(len(z)), index]

    def expert_many(self, k: int, X: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        """Expert ``k`` on a batch: displacements (n, 3), covariances (n, 3, 3) or None."""
        sessions = self.batch_sessions
        if sessions is None:
            outs = []
            for x in X:
                self.load(x)
                outs.append(self.expert(k))
            disp, cov = np.stack([d for d, _ in outs]), np.stack([c for _, c in outs]) if self.heads[k] else None
            return disp, cov
        disp, cov = sessions[1][k].run(["disp", "cov"], {"x": X})
        return disp.astype(float), cov.astype(float) if self.heads[k] else None


def onnxruntime_available() -> bool:
    import importlib.util

    return importlib.util.find_spec("onnxruntime") is not None


def _onnxruntime():
    try:
        import onnxruntime
    except ImportError:
        raise ModelError("the onnx backend needs onnxruntime: pip install 'xionet-sim[onnx]'") from None
    return onnxruntime


def _diag_embed_symbolic(g, x, offset, dim1, dim2):
    """ONNX for ``torch.diag_embed`` on the last axis (the covariance heads' use), which the
    TorchScript exporter lacks: ``x[..., None] * I`` with ``I = EyeLike(outer(x[0], x[0]))``
    (exactly ``diag_embed`` for finite ``x``)."""
    col = g.op("Unsqueeze", x, g.op("Constant", value_t=torch.tensor([-1])))
    row = g.op("Unsqueeze", x, g.op("Constant", value_t=torch.tensor([-2])))
    square = g.op("Mul", col, row)  # [..., n, n]
    flat = g.op("Reshape", square, g.op("Constant", value_t=torch.tensor([-1, 0, 0])))
    eye = g.op("EyeLike", g.op("Gather", flat, g.op("Constant", value_t=torch.tensor(0)), axis_i=0))
    return g.op("Mul", col, eye)


def _export_one(module: torch.nn.Module, f, outputs: list[str], batch: int | None = None,
                W: int = windows.WINDOW) -> None:
    """``module`` as ONNX into ``f``: a dynamic batch axis, or a fixed ``batch`` (the graph's
    shape arithmetic then folds away: ~half the nodes, ~15 % faster for the odometer's 1)."""
    torch.onnx.register_custom_op_symbolic("aten::diag_embed", _diag_embed_symbolic, ONNX_OPSET)
    x = torch.zeros(batch or 2, 6, W)
    axes = None if batch else {"x": {0: "batch"}, **{name: {0: "batch"} for name in outputs}}
    try:
        import onnx  # noqa: F401 -- the exporter needs it; say so in our words
    except ImportError:
        raise ModelError("ONNX export needs onnx: pip install 'xionet-sim[onnx]'") from None
    torch.onnx.export(module.eval(), (x,), f, input_names=["x"], output_names=outputs, dynamic_axes=axes,
                      opset_version=ONNX_OPSET, dynamo=False)


def covariance_heads(run: RunModels) -> dict[str, bool]:
    """Whether each expert predicts its covariance (else the run's fixed covariance stands in)."""
    heads = {}
    for p, m in run.experts.items():
        with torch.no_grad():
            heads[p] = "cov" in m.eval()(torch.zeros(1, 6, windows.WINDOW))
        if not heads[p] and p not in run.fixed_covs:
            raise ModelError(f"{run.origin}: expert '{p}' has no covariance head and no fixed covariance")
    return heads


def _export_bytes(run: RunModels, batch: int | None = None) -> tuple[bytes | None, dict[str, bytes]]:
    import warnings

    def one(module, outputs):
        buf = io.BytesIO()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            _export_one(module, buf, outputs, batch)
        return buf.getvalue()

    heads = covariance_heads(run)
    clf = None if run.classifier is None else one(run.classifier, ["logits"])
    experts = {p: one(_ExpertOutputs(m) if heads[p] else _DispOnly(m), ["disp", "cov"]) for p, m in run.experts.items()}
    return clf, experts


def export_graphs(run: RunModels) -> dict:
    """``run``'s networks as in-memory ONNX graphs: ``batch1`` (one window per call, the
    odometer's) and ``dynamic`` (any batch, for lockstep scoring), each ``(classifier or None,
    {platform: expert})``, and ``heads`` (whether each expert has a covariance head)."""
    return {"batch1": _export_bytes(run, batch=1), "dynamic": _export_bytes(run), "heads": covariance_heads(run)}


class _DispOnly(torch.nn.Module):
    """An expert without a covariance head: ``cov`` is zeros (the fixed covariance replaces it)."""

    def __init__(self, model):
        super().__init__()
        self.model = model

    def forward(self, x):
        disp = self.model(x)["disp"]
        return disp, torch.zeros(disp.shape[0], 3, 3) + 0.0 * disp.sum()


def export_onnx(run: RunModels, out: str | Path, batch: int | None = None) -> Path:
    """Write the run's classifier and experts as ONNX (``x [B, 6, 200]`` in; ``logits``, or
    ``disp`` and ``cov``, out; ``B`` dynamic, or fixed to ``batch``) and :data:`MANIFEST`; each
    file written atomically."""
    if batch is not None and batch < 1:
        raise ModelError(f"ONNX export: field 'batch' is {batch}, expected >= 1 (or none: dynamic)")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    clf, experts = _export_bytes(run, batch)
    files = {}
    for p, blob in experts.items():
        files[p] = f"expert_{p}.onnx"
        with atomic_path(out / files[p], ".onnx") as tmp:
            tmp.write_bytes(blob)
    if clf is not None:
        with atomic_path(out / "classifier.onnx", ".onnx") as tmp:
            tmp.write_bytes(clf)
    has_cov = covariance_heads(run)
    write_json_atomic(out / MANIFEST, {
        "format": 1, "platforms": run.platforms, "classifier": None if clf is None else "classifier.onnx",
        "experts": files, "fixed_covs": {p: c.tolist() for p, c in run.fixed_covs.items()},
        "covariance_head": has_cov, "opset": ONNX_OPSET, "batch": batch or "dynamic",
        "input": "x [batch, 6, 200] float32, network frame",
        "origin": run.origin,
    })
    return out / MANIFEST


# ------------------------------------------------------------------------------ the source
@dataclass
class RoutedModels:
    """The measurement source of the odometer, over either backend: the classifier routes the
    window (when there is one), the chosen expert measures; ``decisions`` records
    ``(window start, platform index, confidence)`` as :class:`.pipeline.RoutedSource` does, and
    a window with no gait keeps the stream's last platform as there (``memory``)."""

    models: TorchModels | OnnxModels
    platforms: list[str]
    fixed_covs: dict[str, np.ndarray] = field(default_factory=dict)
    decisions: list[tuple[int, int, float]] = field(default_factory=list)
    seconds: float = 0.0
    memory: RoutingMemory = field(default_factory=RoutingMemory)

    def measure(self, x: np.ndarray, i: int, j: int):
        t0 = time.perf_counter()
        m = self.models
        m.load(x)
        if m.classifier is not None:
            k, confidence = m.route()
            k = self.memory.decide(x, k, i)
            self.decisions.append((i, k, confidence))
        else:
            k = 0
        disp, cov = m.expert(k)
        name = self.platforms[k]
        if cov is None:
            cov = self.fixed_covs.get(name)
        if cov is None:
            raise ModelError(f"expert '{name}' has no covariance head and no fixed covariance was calibrated for it")
        self.seconds += time.perf_counter() - t0
        return disp, cov

    @staticmethod
    def together(sources: list[RoutedModels]):
        """``filter.runner.run_filters``' ``measure_many`` for per-stream sources over one set of
        models: each round's windows as one batch (:meth:`measure_many`); None when the sources
        do not share their models (each then measures its own)."""
        if not sources or not all(isinstance(s, RoutedModels) and s.models is sources[0].models for s in sources):
            return None
        return lambda asks: sources[0].measure_many([(sources[k], ask.x, ask.i) for k, ask in asks])

    def measure_many(self, windows: list[tuple[RoutedModels, np.ndarray, int]]) -> list[tuple[np.ndarray, np.ndarray]]:
        """Windows of several streams through these networks as one batch: ``windows`` holds
        ``(source, x, i)``, ``source`` the stream's own RoutedModels over the same models, which
        records the stream's decisions; one ``(disp, cov)`` per window, in order."""
        t0 = time.perf_counter()
        m = self.models
        X = np.ascontiguousarray(np.stack([x for _, x, _ in windows]), dtype=np.float32)
        if m.classifier is not None:
            ks, confidences = m.route_many(X)
            ks = np.array([src.memory.decide(x, int(k), i) for (src, x, i), k in zip(windows, ks)], dtype=int)
            for (src, _, i), k, confidence in zip(windows, ks, confidences):
                src.decisions.append((i, int(k), float(confidence)))
        else:
            ks = np.zeros(len(X), dtype=int)
        out: list = [None] * len(X)
        for k in np.unique(ks):
            rows = np.flatnonzero(ks == k)
            disp, cov = m.expert_many(int(k), X[rows])
            name = self.platforms[k]
            if cov is None:
                fixed = self.fixed_covs.get(name)
                if fixed is None:
                    raise ModelError(f"expert '{name}' has no covariance head and no fixed covariance was calibrated "
                                     "for it")
                cov = np.broadcast_to(fixed, (len(rows), 3, 3))
            for r, q in enumerate(rows):
                out[q] = (disp[r], cov[r])
        self.seconds += time.perf_counter() - t0
        return out


# ------------------------------------------------------------------------------ the odometer
class Odometer:
    """Learned inertial odometry on a live IMU stream.

    ``push(t, gyro, accel)`` one sample, ``push_many(t, gyro, accel)`` several: each returns the
    :class:`~xionet_sim.filter.runner.Estimate` of every filter block the samples complete
    (every ``clone_every`` samples: 20 Hz at the defaults), ``update`` naming the outcome of
    the block's measurement. :meth:`finish` ends the stream and returns the whole
    :class:`~xionet_sim.filter.runner.FilterResult`, equal to :func:`.pipeline.run_ekf`'s on
    the same samples, settings and initial state.

    ``init``: the filter's initial state (:func:`.pipeline.ekf_setup` gives the benchmark's);
    without one the odometer waits for ``filter.runner.STATIC_SAMPLES`` samples and starts from
    them at rest (``InitialState.static_start``: levelled, heading 0, the mean gyro as bias).
    """

    attitude_source = ATTITUDE_SOURCE

    def __init__(self, source: RoutedModels, config: EkfConfig | None = None, init: InitialState | None = None):
        self.source = source
        self.config = config or EkfConfig()
        self.filter: OnlineFilter | None = None
        self._waiting: list[tuple[float, np.ndarray, np.ndarray]] = []
        if init is not None:
            self.filter = OnlineFilter(source, self.config, init)

    @classmethod
    def from_run(cls, path: str | Path, backend: str = "torch", config: EkfConfig | None = None,
                 init: InitialState | None = None, threads: int | None = None) -> Odometer:
        """An odometer over the models in ``path`` (see the module docstring for the layouts)."""
        if backend not in BACKENDS:
            raise ModelError(f"odometer: backend {backend!r} is not one of {BACKENDS}")
        return cls(load_models(path, backend, threads), config, init)

    def start(self, init: InitialState, config: EkfConfig | None = None) -> None:
        """Start the filter from ``init`` (and ``config``) before the first sample."""
        if self.filter is not None or self._waiting:
            raise ModelError("odometer: start() must come before the first sample")
        self.config = config or self.config
        self.filter = OnlineFilter(self.source, self.config, init)

    @property
    def platforms(self) -> list[str]:
        return self.source.platforms

    @property
    def decisions(self) -> list[tuple[int, int, float]]:
        return self.source.decisions

    def push(self, t: float, gyro, accel) -> list[Estimate]:
        if self.filter is not None:
            return self.filter.push(t, gyro, accel)
        self._waiting.append((float(t), np.asarray(gyro, dtype=float), np.asarray(accel, dtype=float)))
        if len(self._waiting) < STATIC_SAMPLES:
            return []
        gyro_s = np.array([w[1] for w in self._waiting])
        accel_s = np.array([w[2] for w in self._waiting])
        self.filter = OnlineFilter(self.source, self.config, InitialState.static_start(accel_s, gyro_s))
        waiting, self._waiting = self._waiting, []
        out = []
        for sample in waiting:
            out.extend(self.filter.push(*sample))
        return out

    def push_many(self, t, gyro, accel) -> list[Estimate]:
        """Samples ``t (n,)``, ``gyro (n, 3)``, ``accel (n, 3)`` in order."""
        out, k = [], 0
        while self.filter is None and k < len(t):  # a static start still gathering its second
            out.extend(self.push(t[k], gyro[k], accel[k]))
            k += 1
        if k < len(t):
            out.extend(self.filter.push_many(t[k:], gyro[k:], accel[k:]))
        return out

    def finish(self) -> FilterResult:
        if self.filter is None:
            raise ModelError(f"odometer: {len(self._waiting)} sample(s) pushed, fewer than the {STATIC_SAMPLES} "
                             "a static start needs")
        return self.filter.finish()


def load_models(path: str | Path, backend: str = "torch", threads: int | None = None) -> RoutedModels:
    """The measurement source over the models in ``path`` with ``backend``."""
    path = Path(path)
    if (path / MANIFEST).is_file():
        if backend != "onnx":
            raise ModelError(f"{path}: an ONNX export ({MANIFEST}) runs only with the onnx backend")
        m = OnnxModels.from_export(path, threads or 1)
        return RoutedModels(m, m.platforms, m.fixed_covs)
    run = load_run(path)
    m = TorchModels(run, threads) if backend == "torch" else OnnxModels.from_run(run, threads or 1)
    return RoutedModels(m, run.platforms, run.fixed_covs)

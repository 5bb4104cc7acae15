"""``xionet-sim run`` (the online odometer over a recorded sequence, TUM trajectory out) and
``xionet-sim export`` (a run's classifier and experts as ONNX)."""

from __future__ import annotations

import time
from pathlib import Path


def register(subparsers) -> None:
    p = subparsers.add_parser("run", help="run the trained odometer (classifier + experts + EKF) over a sequence, "
                                          "sample by sample, and write its trajectory in TUM format")
    p.add_argument("--model", required=True, type=Path,
                   help="a benchmark run directory, a 'train' run directory (best.pt) or an ONNX export")
    p.add_argument("--input", required=True, type=Path,
                   help="a sequence file (.h5), a dataset store, or a dataset in a layout 'data info' reads")
    p.add_argument("--sequence", help="which sequence of a store or dataset (default: its first)")
    p.add_argument("--all", action="store_true",
                   help="every sequence of the store or dataset, scored together (their network windows batched: "
                        "several times faster than one by one); --out is then a folder of <sequence>.txt files")
    p.add_argument("--out", required=True, type=Path, help="TUM trajectory file to write (t x y z qx qy qz qw)")
    p.add_argument("--backend", choices=("auto", "torch", "onnx"), default="auto",
                   help="network runtime (auto: onnx for an ONNX export, else torch)")
    p.add_argument("--init", choices=("auto", "ground-truth", "static"), default="auto",
                   help="filter start: from ground truth as the benchmark does (auto: when the sequence has it), "
                        "or from a still first second")
    p.add_argument("--threads", type=int, default=1, help="intra-op threads of the network backend (default 1)")
    p.add_argument("--update-hz", type=float,
                   help="EKF updates (network windows) per second (default: the filter's, 20; the suites "
                        "use 10). The networks cost most of the time: 5 Hz runs about twice as fast "
                        "as 10 Hz, for a few per cent of ATE (README, Speed)")
    p.set_defaults(func=run_handler)

    e = subparsers.add_parser("export", help="export a run's classifier and experts to ONNX")
    e.add_argument("--model", required=True, type=Path, help="a benchmark run directory or a 'train' run directory")
    e.add_argument("--out", required=True, type=Path, help="directory for the .onnx files and onnx.json")
    e.add_argument("--batch", type=int, help="fix the batch size (1: the odometer's, a smaller and faster graph); "
                                            "default: a dynamic batch axis")
    e.set_defaults(func=export_handler)


def _open_input(path: Path):
    """What ``path`` holds, for :func:`read_input` and :func:`read_inputs`: ``("store", store)``,
    ``("file", sequence)`` or ``("dataset", DatasetRead)`` (a layout the readers know)."""
    from ..data import formats
    from ..data.store import DatasetStore, read_sequence
    from ..errors import ConfigError, StoreError

    if not path.exists():
        raise StoreError(f"{path}: no such file or folder")
    if DatasetStore.is_store(path):
        return "store", DatasetStore(path)
    fmt = formats.detect_format(path)
    if path.is_file() and path.suffix in (".h5", ".hdf5") and fmt is None:
        return "file", read_sequence(path)
    if fmt is None:
        raise ConfigError(f"{path}: not a store, a sequence file or a known dataset layout ({', '.join(formats.names())})")
    return "dataset", formats.read_dataset(formats.get_format(fmt), path)


def read_inputs(path: Path) -> tuple[list, list[str]]:
    """Every sequence of a sequence file, a store, or a dataset layout the readers know, and a
    note for each item skipped (a dataset reader's failures: one bad recording never aborts)."""
    kind, found = _open_input(path)
    if kind == "store":
        return [found.load(n) for n in found.names()], []
    if kind == "file":
        return [found], []
    return found.sequences, [f"{s.path}: {s.reason}" for s in found.failed]


def read_input(path: Path, name: str | None = None):
    """One sequence from a sequence file, a store, or a dataset layout the readers know."""
    from ..errors import ConfigError, StoreError

    kind, found = _open_input(path)
    if kind == "file":
        return found
    if kind == "store":
        names = found.names()
        if not names:
            raise StoreError(f"{path}: the store holds no sequences")
        if name is not None and name not in names:
            raise ConfigError(f"{path}: no sequence '{name}' (option --sequence); it holds {', '.join(names[:10])}")
        return found.load(name or names[0])
    seqs = {s.name: s for s in found.sequences}
    if not seqs:
        raise StoreError(f"{path}: no readable sequence ({found.summary()})")
    if name is not None and name not in seqs:
        raise ConfigError(f"{path}: no sequence '{name}' (option --sequence); it holds {', '.join(sorted(seqs)[:10])}")
    return seqs[name] if name else found.sequences[0]


def write_tum(path: Path, t, p, q_wxyz) -> int:
    """A TUM trajectory (``t x y z qx qy qz qw``: TUM's quaternion is scalar-last), atomically;
    samples with a non-finite pose (a diverged filter) are left out. Returns the rows written."""
    import numpy as np

    from ..data.store import atomic_path

    rows = np.column_stack([t, p, q_wxyz[:, 1:4], q_wxyz[:, 0]])
    rows = rows[np.isfinite(rows).all(axis=1)]
    with atomic_path(path, ".txt") as tmp:
        np.savetxt(tmp, rows, fmt="%.9f", header="t x y z qx qy qz qw", comments="# ")
    return len(rows)


def run_handler(args) -> int:
    from ..errors import ConfigError
    from ..eval.online import MANIFEST, Odometer
    from ..eval.pipeline import ekf_setup

    if args.backend == "auto":
        args.backend = "onnx" if (args.model / MANIFEST).is_file() else "torch"
    if args.all:
        if args.sequence:
            raise ConfigError("--all scores every sequence: leave out --sequence")
        return run_all(args)
    seq = read_input(args.input, args.sequence)
    from_gt = _ground_truth_start(seq, args.init, args.input)
    config = _config(seq, args.update_hz)
    odo = Odometer.from_run(args.model, backend=args.backend, config=config, threads=args.threads)
    if from_gt:
        setup = ekf_setup(seq, config)  # the benchmark's start: its trajectory is the offline pipeline's
        seq = setup.part
        odo.start(setup.init, setup.config)
        how = "ground truth at the first valid sample"
    else:
        how = "static start (first second at rest)"
    t0 = time.perf_counter()
    odo.push_many(seq.t, seq.gyro, seq.accel)
    result = odo.finish()
    seconds = time.perf_counter() - t0
    n = write_tum(args.out, result.t, result.p, result.q)
    duration = float(seq.t[-1] - seq.t[0])
    print(f"{seq.name}: {len(seq.t)} samples ({duration:.1f} s), {len(result.updates.i)} updates "
          f"({result.stats.accepted} accepted, {seq.rate_hz / config.update_every:g} Hz), start: {how}, "
          f"backend {args.backend}")
    if odo.decisions:
        counts = {p: sum(k == i for _, k, _ in odo.decisions) for i, p in enumerate(odo.platforms)}
        print("  routed windows: " + ", ".join(f"{p} {c}" for p, c in counts.items()))
    if result.stats.diverged:
        print(f"  filter diverged at {result.stats.diverged_at_s:.1f} s: {result.stats.diverged}")
    print(f"  {seconds:.2f} s wall ({duration / max(seconds, 1e-9):.1f}x real time); wrote {n} poses to {args.out}")
    return 0


def _config(seq, update_hz: float | None):
    """The EKF settings ``run`` uses on ``seq``: the benchmark's (``ekf_config_for``), at
    ``--update-hz`` updates per second when given (a whole number of the filter's clone steps)."""
    import dataclasses

    from ..errors import ConfigError
    from ..eval.pipeline import ekf_config_for

    config = ekf_config_for(seq)
    if update_hz is None:
        return config
    every = seq.rate_hz / update_hz if update_hz > 0 else 0.0
    steps = round(every / config.clone_every) if every > 0 else 0
    if steps < 1 or abs(steps * config.clone_every - every) > 1e-6 * every:
        rates = ", ".join(f"{seq.rate_hz / (k * config.clone_every):g}" for k in (1, 2, 4, 5, 10, 20))
        raise ConfigError(f"--update-hz: {update_hz:g} Hz is not a whole number of the filter's clone steps "
                          f"({config.clone_every} samples at {seq.rate_hz:g} Hz) in sequence '{seq.name}'; "
                          f"use e.g. {rates}")
    return dataclasses.replace(config, update_every=steps * config.clone_every)


def _ground_truth_start(seq, init_mode: str, where) -> bool:
    """Whether ``run`` starts ``seq`` from ground truth (``--init``: ``auto`` where it has a
    ground-truth pose, ``ground-truth`` insists on one, ``static`` never)."""
    from ..errors import ConfigError

    has_gt = seq.target_p is not None and seq.gt_q is not None
    if init_mode == "ground-truth" and not has_gt:
        raise ConfigError(f"{where}: --init ground-truth, but sequence '{seq.name}' has no ground-truth pose")
    return has_gt and init_mode != "static"


def _start(seq, config, init_mode: str, where):
    """The filter's start on ``seq`` as ``run --all`` does it: the benchmark's ground-truth start
    (:func:`_ground_truth_start`), else a still first second."""
    from ..errors import ConfigError
    from ..eval.pipeline import ekf_setup
    from ..filter.runner import STATIC_SAMPLES, InitialState

    if _ground_truth_start(seq, init_mode, where):
        setup = ekf_setup(seq, config)
        return setup.part, setup.config, setup.init, "ground truth"
    if len(seq.t) < STATIC_SAMPLES + 2:
        raise ConfigError(f"sequence '{seq.name}': {len(seq.t)} samples, too short for a static start")
    return seq, config, InitialState.static_start(seq.accel, seq.gyro), "static"


def run_all(args) -> int:
    """``run --all``: every sequence through the same networks in lockstep
    (``filter.runner.run_filters``; each round of updates runs the networks on one batch),
    a TUM file per sequence in ``--out``; a sequence that cannot start is reported and skipped.
    Exit 0 when every sequence was written, 1 when some were skipped."""
    from ..errors import StoreError, XIONetSimError
    from ..eval.online import RoutedModels, load_models
    from ..filter.runner import FilterJob, run_filters

    seqs, notes = read_inputs(args.input)
    base = load_models(args.model, args.backend, args.threads)
    jobs, kept = [], []
    for seq in seqs:
        try:
            part, config, init, how = _start(seq, _config(seq, args.update_hz), args.init, args.input)
        except XIONetSimError as exc:
            notes.append(f"{seq.name}: {exc}")
            continue
        src = RoutedModels(base.models, base.platforms, base.fixed_covs)
        jobs.append(FilterJob(part.t, part.gyro, part.accel, src, config, init))
        kept.append((part, how, src))
    if not jobs:
        raise StoreError(f"{args.input}: no sequence could be scored" + (f" ({notes[0]})" if notes else ""))
    args.out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    results = run_filters(jobs, RoutedModels.together([src for _, _, src in kept]))
    seconds = time.perf_counter() - t0
    total = 0.0
    for (part, how, src), res in zip(kept, results):
        out = args.out / f"{_safe_name(part.name)}.txt"
        n = write_tum(out, res.t, res.p, res.q)
        duration = float(part.t[-1] - part.t[0])
        total += duration
        routed = ""
        if src.decisions:
            counts = {p: sum(k == i for _, k, _ in src.decisions) for i, p in enumerate(src.platforms)}
            routed = "; routed " + ", ".join(f"{p} {c}" for p, c in counts.items())
        end = f"; diverged at {res.stats.diverged_at_s:.1f} s" if res.stats.diverged else ""
        print(f"{part.name}: {duration:.1f} s, {res.stats.accepted}/{len(res.updates.i)} updates accepted "
              f"({part.rate_hz / res.config.update_every:g} Hz), "
              f"start {how}{routed}{end}; {n} poses -> {out}")
    for note in notes:
        print(f"skipped {note}")
    print(f"{len(results)} sequence(s), {total:.0f} s of IMU in {seconds:.1f} s wall "
          f"({total / max(seconds, 1e-9):.1f}x real time), backend {args.backend}"
          + (f"; {len(notes)} skipped" if notes else ""))
    return 1 if notes else 0


def _safe_name(name: str) -> str:
    """A sequence name as a file name (path separators and odd characters replaced)."""
    import re

    return re.sub(r"[^A-Za-z0-9._-]+", "_", name).strip("._") or "sequence"


def export_handler(args) -> int:
    from ..eval.online import export_onnx, load_run

    run = load_run(args.model)
    manifest = export_onnx(run, args.out, args.batch)
    print(f"exported {'classifier + ' if run.classifier is not None else ''}{len(run.experts)} expert(s) "
          f"({', '.join(run.platforms)}) to {args.out}; manifest {manifest.name}")
    return 0

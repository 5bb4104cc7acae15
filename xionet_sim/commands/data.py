"""``xionet-sim data``: inspect datasets, convert real datasets into the native store, export.

* ``data info PATH``: a native store (manifest.json), one native ``.h5`` sequence, or a raw
  dataset in any registered format (detected, or ``--format``).
* ``data convert --from FORMAT SRC DST``: read, resample to ``--rate`` Hz, validate, write a
  store. A new DST is built in a temporary folder beside it and renamed into place only when
  every sequence converted, so a failed first convert leaves no DST. Converting into an
  existing store adds the missing sequences one by one (each write atomic) and skips those
  already there unless ``--overwrite``: an interrupted convert resumes where it stopped.
* ``data export --to ronin|tlio|go2csv STORE OUT``: the writers, so peer tools can read
  simulated or converted data.

Split rule for ``--split auto``: a split the source declares (TLIO's lists, RoNIN's lists)
wins; otherwise ``sha256(f"{seed}:{name}")`` taken as an integer, modulo 100, gives train for
0-69, val for 70-84, test for 85-99. It depends only on the name and the seed, so the same
sequence lands in the same split whatever else is converted with it.
"""

from __future__ import annotations

import contextlib
import hashlib
import inspect
import json
import os
import shutil
import sys
import tempfile
from pathlib import Path

import h5py

from ..data import formats
from ..data.sequence import CANONICAL_RATE_HZ, ImuSequence, resample, validate
from ..data.store import SPLITS, DatasetStore, read_sequence, usual_mode
from ..errors import ConfigError, StoreError

SPLIT_FRACTIONS = (70, 85)
"""``sha256 % 100`` below 70 -> train, below 85 -> val, else test."""


def register(subparsers) -> None:
    p = subparsers.add_parser("data", help="inspect, convert and export datasets",
                              description="Inspect datasets, convert real datasets into the native store, export to peer formats.")
    sub = p.add_subparsers(dest="data_command", metavar="SUBCOMMAND")
    sub.required = True

    info = sub.add_parser("info", help="summarise a store, a sequence file or a raw dataset",
                          description="List sequences (platform, device, samples, rate, duration, ground truth, gaps) with totals.")
    info.add_argument("path", type=Path, help="store folder, .h5 sequence file, or raw dataset folder")
    info.add_argument("--format", choices=formats.names(), help="raw dataset format (default: detect)")
    info.add_argument("--json", action="store_true", help="print JSON instead of a table")
    info.set_defaults(func=cmd_info)

    conv = sub.add_parser("convert", help="convert a real dataset into the native store",
                          description="Read a dataset, resample to a uniform rate, validate, and write a native store.")
    conv.add_argument("--from", dest="fmt", required=True, choices=formats.names(), help="source format")
    conv.add_argument("src", type=Path, help="source dataset folder (or one sequence)")
    conv.add_argument("dst", type=Path, help="destination store folder")
    conv.add_argument("--rate", type=float, default=CANONICAL_RATE_HZ, help="output rate in Hz (default %(default)s)")
    conv.add_argument("--split", default="auto", choices=("auto",) + SPLITS,
                      help="split for every sequence; auto = the source's split if it has one, else a hash of the name")
    conv.add_argument("--seed", type=int, default=0, help="seed of the auto split hash (default %(default)s)")
    conv.add_argument("--overwrite", action="store_true", help="replace sequences already in DST")
    conv.add_argument("--option", action="append", default=[], metavar="KEY=VALUE",
                      help="reader option, e.g. gyro=uncalibrated (tyrex), imu_topic=stim320_imu (grandtour)")
    conv.set_defaults(func=cmd_convert)

    exp = sub.add_parser("export", help="write a store in a peer format (ronin, tlio, go2csv)",
                         description="Write every sequence of a store in a peer tool's layout into a new folder.")
    exp.add_argument("--to", dest="fmt", required=True, choices=("ronin", "tlio", "go2csv"), help="target format")
    exp.add_argument("store", type=Path, help="native store folder")
    exp.add_argument("out", type=Path, help="new output folder")
    exp.set_defaults(func=cmd_export)


# ---- helpers -------------------------------------------------------------------------------

def auto_split(name: str, seed: int = 0) -> str:
    """Deterministic split from the name and seed (see the module docstring)."""
    k = int(hashlib.sha256(f"{seed}:{name}".encode()).hexdigest(), 16) % 100
    return "train" if k < SPLIT_FRACTIONS[0] else "val" if k < SPLIT_FRACTIONS[1] else "test"


def _options(pairs: list[str]) -> dict:
    out = {}
    for pair in pairs:
        if "=" not in pair:
            raise ConfigError(f"--option {pair!r}: expected KEY=VALUE")
        key, value = (x.strip() for x in pair.split("=", 1))
        flags = {"true": True, "yes": True, "false": False, "no": False}
        out[key] = flags.get(value.lower(), value)
    return out


def _check_options(fmt, options: dict) -> None:
    """Reject reader options the format does not take (a typo must not be ignored)."""
    params = inspect.signature(fmt.read).parameters
    known = [n for n, p in params.items() if n != "path" and p.kind not in (p.VAR_KEYWORD, p.VAR_POSITIONAL)]
    for key in options:
        if key not in known:
            raise ConfigError(f"--option {key}: not an option of the {fmt.NAME} reader (options: {', '.join(known) or 'none'})")


def _describe(seq: ImuSequence) -> dict:
    m = seq.meta
    return {
        "name": seq.name,
        "platform": seq.platform,
        "carrying_mode": m.get("carrying_mode"),
        "device": m.get("device") or m.get("robot"),
        "samples": len(seq),
        "rate_hz": round(m.get("native_rate_hz") or seq.rate_hz, 3),
        "duration_s": round(seq.duration, 3),
        "ground_truth": seq.has_ground_truth,
        "gt_valid_fraction": round(float(seq.valid.mean()), 4) if seq.has_ground_truth else None,
        "gaps": len(m.get("gaps", [])),
        "split": m.get("split"),
    }


def _store_row(store: DatasetStore, e) -> dict:
    """A table row from the manifest plus the sequence file's metadata (attributes only)."""
    meta: dict = {}
    with contextlib.suppress(OSError, ValueError, KeyError), h5py.File(store.root / e.file, "r") as f:
        meta = json.loads(f.attrs.get("meta", "{}"))
    return {"name": e.name, "platform": e.platform, "carrying_mode": meta.get("carrying_mode"),
            "device": meta.get("device") or meta.get("robot"), "samples": e.samples, "rate_hz": e.rate_hz,
            "native_rate_hz": meta.get("native_rate_hz"), "duration_s": e.duration_s,
            "ground_truth": e.has_ground_truth, "gt_valid_fraction": None, "gaps": len(meta.get("gaps", [])),
            "split": e.split}


def _totals(rows: list[dict]) -> dict:
    def group(key):
        out: dict = {}
        for r in rows:
            slot = out.setdefault(r[key] or "-", {"sequences": 0, "hours": 0.0})
            slot["sequences"] += 1
            slot["hours"] = round(slot["hours"] + r["duration_s"] / 3600.0, 6)
        return out

    return {"sequences": len(rows), "hours": round(sum(r["duration_s"] for r in rows) / 3600.0, 6),
            "by_platform": group("platform"), "by_split": group("split")}


def _print_table(kind: str, path: Path, rows: list[dict], totals: dict, info: dict | None = None) -> None:
    print(f"{path}: {kind}")
    if info:
        print("source: " + ", ".join(f"{k}={v}" for k, v in info.items() if k in ("source_format", "source_path", "conversion")))
    header = f"{'name':<40} {'platform':<10} {'mode/device':<30} {'samples':>8} {'rate Hz':>8} {'dur s':>8} {'gt':>5} {'gaps':>4} {'split':<5}"
    print(header)
    print("-" * len(header))
    for r in rows:
        who = r["carrying_mode"] or r["device"] or "-"
        if r["carrying_mode"] and r["device"]:
            who = f"{r['carrying_mode']}/{r['device']}"
        gt = "no" if not r["ground_truth"] else ("yes" if r["gt_valid_fraction"] in (None, 1.0) else f"{100 * r['gt_valid_fraction']:.0f}%")
        print(f"{r['name'][:40]:<40} {r['platform']:<10} {who[:30]:<30} {r['samples']:>8} {r['rate_hz']:>8.1f} "
              f"{r['duration_s']:>8.1f} {gt:>5} {r['gaps']:>4} {r['split'] or '-':<5}")
    print(f"total: {totals['sequences']} sequence(s), {totals['hours']:.3f} h")
    print("platforms: " + ", ".join(f"{k} {v['sequences']} ({v['hours']:.3f} h)" for k, v in totals["by_platform"].items()))
    print("splits: " + ", ".join(f"{k} {v['sequences']} ({v['hours']:.3f} h)" for k, v in totals["by_split"].items()))


# ---- info ----------------------------------------------------------------------------------

def cmd_info(args) -> int:
    path: Path = args.path
    if not path.exists():
        raise StoreError(f"{path}: no such file or folder")
    if DatasetStore.is_store(path):
        store = DatasetStore(path)
        rows = sorted((_store_row(store, e) for e in store.entries.values()), key=lambda r: r["name"])
        kind, extra = "native store", {"info": store.info}
    elif path.is_file() and path.suffix in (".h5", ".hdf5") and formats.detect_format(path) is None:
        seq = read_sequence(path)
        rows, kind, extra = [_describe(seq)], "native sequence file", {}
    else:
        name = args.format or formats.detect_format(path)
        if name is None:
            raise ConfigError(f"{path}: not a store, a sequence file or a known dataset layout ({', '.join(formats.names())}); pass --format")
        fmt = formats.get_format(name)
        rows = [_describe(s) for s in fmt.read(path)]
        kind, extra = f"{name} dataset", {"format": name}
    totals = _totals(rows)
    if args.json:
        print(json.dumps({"path": str(path), "kind": kind, "sequences": rows, "totals": totals, **extra}, indent=2, default=str))
    else:
        _print_table(kind, path, rows, totals, extra.get("info"))
    return 0


# ---- convert -------------------------------------------------------------------------------

def convert(fmt_name: str, src: Path, dst: Path, rate: float = CANONICAL_RATE_HZ, split: str = "auto", seed: int = 0,
            overwrite: bool = False, options: dict | None = None, progress: bool = True) -> dict:
    """Convert ``src`` (format ``fmt_name``) into the store ``dst``; returns counts."""
    fmt = formats.get_format(fmt_name)
    options = options or {}
    if not src.exists():
        raise StoreError(f"{src}: no such file or folder")
    if rate <= 0:
        raise ConfigError(f"--rate {rate}: expected a positive rate in Hz")
    _check_options(fmt, options)
    units = fmt.sequences(src, **options)
    conversion = {"source_format": fmt_name, "source_path": str(src.resolve()), "rate_hz": rate,
                  "split": split, "seed": seed, "options": options}
    info = {"source_format": fmt_name, "source_path": str(src.resolve()),
            "conversion": {k: conversion[k] for k in ("rate_hz", "split", "seed", "options")},
            "conversions": [conversion], "created_by": "xionet-sim data convert"}
    fresh = not DatasetStore.is_store(dst)
    if fresh and dst.exists() and (not dst.is_dir() or any(dst.iterdir())):
        raise StoreError(f"{dst}: exists and is not a dataset store; choose a new destination")
    if fresh:
        dst.parent.mkdir(parents=True, exist_ok=True)
        work = Path(tempfile.mkdtemp(prefix=f".{dst.name}.", suffix=".partial", dir=dst.parent))
        store = DatasetStore(work, create=True, info=info)
    else:
        work = dst
        store = DatasetStore(dst)
        store.set_info(conversions=list(store.info.get("conversions", [])) + [conversion])
    counts = {"written": 0, "skipped": 0}
    try:
        bar = _progress(units, progress)
        for unit in bar:
            if not overwrite and fmt.sequence_name(unit, **options) in store:
                counts["skipped"] += 1
                continue
            for seq in fmt.read(unit, **options):
                if seq.name in store and not overwrite:
                    counts["skipped"] += 1
                    continue
                out = resample(seq, rate)
                validate(out, where=seq.source.get("path") or str(unit))
                chosen = split
                if split == "auto":
                    declared = seq.meta.get("split")
                    chosen = declared if declared in SPLITS else auto_split(seq.name, seed)
                out.meta["split"] = chosen
                store.add(out, chosen)
                counts["written"] += 1
        if fresh:
            if dst.exists():
                dst.rmdir()  # an empty folder the user made
            usual_mode(work)
            os.replace(work, dst)
    except BaseException:
        if fresh:
            shutil.rmtree(work, ignore_errors=True)
        raise
    counts["sequences"] = len(DatasetStore(dst))
    return counts


def _progress(items, enabled: bool):
    if not enabled or not sys.stderr.isatty():
        return items
    from tqdm import tqdm

    return tqdm(items, desc="convert", unit="seq")


def cmd_convert(args) -> int:
    counts = convert(args.fmt, args.src, args.dst, rate=args.rate, split=args.split, seed=args.seed,
                     overwrite=args.overwrite, options=_options(args.option))
    print(f"{args.dst}: wrote {counts['written']} sequence(s), skipped {counts['skipped']} already present; "
          f"store holds {counts['sequences']}")
    return 0


# ---- export --------------------------------------------------------------------------------

def cmd_export(args) -> int:
    store = DatasetStore(args.store)
    fmt = formats.get_format(args.fmt)
    splits = {e.name: e.split for e in store.entries.values()}
    if args.fmt == "go2csv":
        written = fmt.write(iter(store), args.out)
    else:
        written = fmt.write(iter(store), args.out, splits=splits)
    print(f"{args.out}: wrote {len(written)} sequence(s) in {args.fmt} layout")
    return 0

"""``xionet-sim data``: inspect datasets, convert real datasets into the native store, export.

* ``data info PATH``: a native store (manifest.json), one native ``.h5`` sequence, or a raw
  dataset in any registered format (detected, or ``--format``).
* ``data convert --from FORMAT SRC DST``: :func:`xionet_sim.data.convert.convert` (read,
  resample to ``--rate`` Hz, validate, write a store atomically; resumable).
* ``data export --to ronin|tlio|go2csv|rosbag STORE OUT``: the writers, so peer tools can read
  simulated or converted data.
* ``data verify STORE``: check every file of a store against the manifest's size and sha256
  (for stores copied around); ``--repair`` regenerates damaged or missing sequences of a
  generated store whose parameters this xionet-sim can run (``sim.generate.config_from_store``)
  and otherwise drops their entries (and the damaged files).

Integrity: ``data info`` on a store checks every file too, marks rows ``missing`` or
``damaged`` and exits 1 when any is; ``data verify`` exits 0 when the store is intact (after
``--repair``: when nothing is left to repair), 1 otherwise. Usage and format errors exit 2.

Datasets as shipped (``formats.reading``): folders that are not recordings (Tyrex's ``calib_*``)
are listed as set aside; a recording that fails to read or validate is listed with its file,
field and reason and skipped; the command reads the rest, prints a summary and exits 0. With
``--strict`` a failed recording makes ``info`` exit 2 after the listing and ``convert`` stop at
once (a new store is then not created). Folders that are not recordings never fail a run.

Split rule for ``--split auto``: :class:`~xionet_sim.data.convert.HashSplit` (a split the source
declares wins; otherwise a hash of seed and name gives 70/15/15).
"""

from __future__ import annotations

import json
from pathlib import Path

import h5py

from ..config import parse_key_values
from ..data import formats
from ..data.sequence import CANONICAL_RATE_HZ, ImuSequence
from ..data.store import SPLITS, DatasetStore, FileProblem, read_sequence
from ..errors import ConfigError, StoreError, XIONetSimError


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
    info.add_argument("--strict", action="store_true", help="exit 2 if any recording fails to read (default: list it and go on)")
    info.add_argument("--option", action="append", default=[], metavar="KEY=VALUE",
                      help="reader option of a raw dataset, e.g. imu_topic=/imu (rosbag)")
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
    conv.add_argument("--strict", action="store_true",
                      help="stop at the first recording that fails (default: report it, convert the rest)")
    conv.set_defaults(func=cmd_convert)

    ver = sub.add_parser("verify", help="check a store's files against its manifest (size, sha256)",
                         description="Report sequences whose file is missing or does not match the size and sha256 "
                                     "recorded in the manifest; --repair regenerates them (generated stores) or drops them.")
    ver.add_argument("store", type=Path, help="native store folder")
    ver.add_argument("--repair", action="store_true",
                     help="regenerate damaged sequences of a generated store, else drop their entries and files")
    ver.add_argument("--json", action="store_true", help="print JSON instead of lines")
    ver.add_argument("--no-progress", action="store_true", help="no progress bar while regenerating")
    ver.set_defaults(func=cmd_verify)

    exp = sub.add_parser("export", help="write a store in a peer format (ronin, tlio, go2csv, rosbag)",
                         description="Write every sequence of a store in a peer tool's layout into a new folder.")
    exp.add_argument("--to", dest="fmt", required=True, choices=("ronin", "tlio", "go2csv", "rosbag"),
                     help="target format")
    exp.add_argument("store", type=Path, help="native store folder")
    exp.add_argument("out", type=Path, help="new output folder")
    exp.add_argument("--option", action="append", default=[], metavar="KEY=VALUE",
                     help="writer option, e.g. storage=sqlite3 (rosbag; default mcap)")
    exp.set_defaults(func=cmd_export)


# ---- helpers -------------------------------------------------------------------------------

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
        "status": "ok",
        "notes": list(m.get("notes", [])),
    }


def _store_row(store: DatasetStore, e, problem: FileProblem | None) -> dict:
    """A table row from the manifest plus the sequence file's metadata (attributes only)."""
    meta: dict = {}
    if problem is None:
        try:
            with h5py.File(store.root / e.file, "r") as f:
                meta = json.loads(f.attrs.get("meta", "{}"))
        except (OSError, ValueError) as exc:  # matches its checksum, yet unreadable: report, do not hide
            problem = FileProblem(e.name, e.file, "damaged", f"{store.root / e.file}: unreadable ({exc})")
    return {"name": e.name, "platform": e.platform, "carrying_mode": meta.get("carrying_mode"),
            "device": meta.get("device") or meta.get("robot"), "samples": e.samples, "rate_hz": e.rate_hz,
            "native_rate_hz": meta.get("native_rate_hz"), "duration_s": e.duration_s,
            "ground_truth": e.has_ground_truth, "gt_valid_fraction": None, "gaps": len(meta.get("gaps", [])),
            "split": e.split, "status": problem.kind if problem else "ok",
            **({"problem": problem.detail} if problem else {})}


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
        problems = {p.name: p for p in store.verify()}
        rows = sorted((_store_row(store, e, problems.get(e.name)) for e in store.entries.values()),
                      key=lambda r: r["name"])
        kind, extra = "native store", {"info": store.info}
    elif path.is_file() and path.suffix in (".h5", ".hdf5") and formats.detect_format(path) is None:
        seq = read_sequence(path)
        rows, kind, extra = [_describe(seq)], "native sequence file", {}
    else:
        name = args.format or formats.detect_format(path)
        if name is None:
            raise ConfigError(f"{path}: not a store, a sequence file or a known dataset layout ({', '.join(formats.names())}); pass --format")
        from ..data.convert import check_reader_options

        fmt, options = formats.get_format(name), parse_key_values(args.option)
        check_reader_options(fmt, options)
        result = formats.read_dataset(fmt, path, **options)
        rows = [_describe(s) for s in result.sequences]
        skipped = [s.to_json() for s in result.skipped]
        kind, extra = f"{name} dataset", {"format": name, "skipped": skipped, "summary": result.summary()}
    totals = _totals(rows)
    failed = [s for s in extra.get("skipped", []) if s["kind"] == formats.FAILED]
    if args.json:
        print(json.dumps({"path": str(path), "kind": kind, "sequences": rows, "totals": totals, **extra}, indent=2, default=str))
    else:
        _print_table(kind, path, rows, totals, extra.get("info"))
        for s in extra.get("skipped", []):
            print(formats.Skipped(**s).line())
        for r in rows:
            for note in r.get("notes", []):
                print(f"note: {r['name']}: {note}")
        if "summary" in extra:
            print(extra["summary"])
        _print_problems(path, [r for r in rows if r.get("status", "ok") != "ok"])
    if args.strict and failed:
        return 2
    return 1 if any(r.get("status", "ok") != "ok" for r in rows) else 0


def _print_problems(path: Path, rows: list[dict]) -> None:
    for r in rows:
        print(f"{r['status']}: {r['name']}: {r['problem']}")
    if rows:
        print(f"{path}: {len(rows)} sequence file(s) missing or damaged; "
              f"'xionet-sim data verify --repair {path}' regenerates or drops them")


# ---- convert -------------------------------------------------------------------------------

def cmd_convert(args) -> int:
    from ..data.convert import FixedSplit, HashSplit, convert

    split = HashSplit(seed=args.seed) if args.split == "auto" else FixedSplit(args.split)
    report = convert(args.fmt, args.src, args.dst, rate=args.rate, split=split, overwrite=args.overwrite,
                     options=parse_key_values(args.option), strict=args.strict)
    for s in report.skipped:
        print(s.line())
    if report.repaired:
        print(f"{args.dst}: {report.repaired} stored file(s) were missing or damaged and were converted again")
    print(f"{args.dst}: wrote {report.written} sequence(s), skipped {report.already_present} already present, "
          f"{len(report.failed)} failed, {len(report.skipped) - len(report.failed)} not recordings; "
          f"store holds {report.sequences}")
    return 0


# ---- verify --------------------------------------------------------------------------------

def cmd_verify(args) -> int:
    store = DatasetStore(args.store)
    problems = store.verify()
    actions: list[str] = []
    if args.repair and problems:
        actions = _repair(store, problems, progress=not args.no_progress)
        store = DatasetStore(args.store)
        left = store.verify()
    else:
        left = problems
    if args.json:
        print(json.dumps({"path": str(args.store), "sequences": len(store), "problems": [p.to_json() for p in problems],
                          "actions": actions, "remaining": [p.to_json() for p in left]}, indent=2))
    else:
        for p in problems:
            print(f"{p.kind}: {p.name}: {p.detail}")
        for a in actions:
            print(a)
        state = "intact" if not left else f"{len(left)} missing or damaged"
        print(f"{args.store}: {len(store)} sequence(s), {len(problems)} problem(s) found, {state}"
              + ("" if args.repair or not left else "; --repair regenerates or drops them"))
    return 1 if left else 0


def _repair(store: DatasetStore, problems: list[FileProblem], progress: bool) -> list[str]:
    """Regenerate (a generated store this xionet-sim can run again) or drop the damaged entries."""
    if store.info.get("generation") is not None:
        from ..sim.generate import config_from_store, generate

        try:
            config = config_from_store(store)
        except XIONetSimError as exc:
            reason = f"cannot regenerate ({exc}); dropping instead"
        else:
            generate(config, progress=progress)
            return [f"regenerated {p.name}" for p in problems]
    else:
        reason = None
    actions = [reason] if reason else []
    for p in problems:
        store.remove(p.name)
        actions.append(f"dropped {p.name} ({p.kind})")
    return actions


# ---- export --------------------------------------------------------------------------------

def cmd_export(args) -> int:
    store = DatasetStore(args.store)
    fmt = formats.get_format(args.fmt)
    splits = {e.name: e.split for e in store.entries.values()}
    options = parse_key_values(args.option)
    takes = {"rosbag": ("storage",)}.get(args.fmt, ())
    for key in options:
        if key not in takes:
            raise ConfigError(f"--option {key}: not an option of the {args.fmt} writer (options: {', '.join(takes) or 'none'})")
    if args.fmt == "go2csv":
        written = fmt.write(iter(store), args.out)
    else:
        written = fmt.write(iter(store), args.out, splits=splits, **options)
    print(f"{args.out}: wrote {len(written)} sequence(s) in {args.fmt} layout")
    return 0

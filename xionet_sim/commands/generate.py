"""``xionet-sim generate``: simulate a dataset of sequences into a native store.

Flags override a ``--config FILE.toml`` (table ``[generate]``, fields of
:class:`xionet_sim.sim.generate.GenerateConfig`); ``--option key=value`` adds simulator
options (the value is read as JSON when it parses, else kept as a string), ``--scenario NAME``
is short for ``--option scenario=NAME``. Exit status 0 when every sequence exists, 1 when some
sequence failed every attempt (listed in the manifest), 2 on a usage or data error.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from ..config import parse_key_values
from ..errors import ConfigError

FLAG_FIELDS = ("platform", "sequences", "duration", "imu", "seed", "out", "workers", "backend", "max_attempts", "name_prefix",
               "ray_address")


def _defaults() -> dict:
    """``GenerateConfig``'s field defaults (the one place they are stated), for the help texts."""
    import dataclasses

    from ..sim.generate import GenerateConfig

    return {f.name: f.default for f in dataclasses.fields(GenerateConfig) if f.default is not dataclasses.MISSING}


def register(subparsers) -> None:
    from ..sim.generate import SIMULATORS

    d = _defaults()

    p = subparsers.add_parser(
        "generate",
        help="simulate quadruped or pedestrian IMU sequences into a dataset store",
        description="Simulate seeded sequences with ground truth into a store with train/val/test splits; "
        "resumable (stored sequences are skipped) and deterministic whatever the worker count.",
    )
    p.add_argument("--config", type=Path, help="TOML file with a [generate] table (flags given here override it)")
    p.add_argument("--platform", help=f"simulator: {', '.join(sorted(SIMULATORS))} (default {d['platform']})")
    p.add_argument("--sequences", type=int, help=f"number of sequences (default {d['sequences']})")
    p.add_argument("--duration", type=float, help=f"seconds per sequence (default {d['duration']:g})")
    p.add_argument("--imu", help="IMU preset (ideal, tactical, mems, phone, phone_2g, phone_2g_100hz, phone_8g_200hz, aliases), a phone fleet (phones: one phone model drawn per sequence) or a .toml file; default per platform (pedestrian: phones)")
    p.add_argument("--seed", type=int, help=f"dataset seed (default {d['seed']})")
    p.add_argument("--out", help="store directory")
    p.add_argument("--workers", type=int, help=f"parallel simulator processes (default {d['workers']})")
    p.add_argument("--backend", choices=("process", "ray"), help=f"parallel backend (default {d['backend']}; ray needs xionet-sim[ray])")
    p.add_argument("--ray-address", dest="ray_address", metavar="ADDRESS",
                   help="with --backend ray: the cluster to join (ray://HEAD:10001, auto; default $RAY_ADDRESS, "
                   "else a local instance with --workers CPUs); see docs/scaling.md")
    p.add_argument("--scenario", help="scenario family, passed to the simulator as option 'scenario'")
    p.add_argument("--option", action="append", default=[], metavar="KEY=VALUE", help="simulator option (repeatable)")
    p.add_argument("--splits", type=float, nargs=3, metavar=("TRAIN", "VAL", "TEST"), help=f"split fractions (default {' '.join(f'{v:g}' for v in d['splits'])})")
    p.add_argument("--max-attempts", type=int, dest="max_attempts", help=f"runs per sequence before it counts as failed (default {d['max_attempts']})")
    p.add_argument("--name-prefix", dest="name_prefix", help="sequence names are PREFIX_00000, ... (default: the platform)")
    p.add_argument("--overwrite", action="store_true", help="replace a store generated with other parameters")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_generate)


def build_config(args: argparse.Namespace):
    from ..config import from_dict, load_toml, to_dict
    from ..sim.generate import GenerateConfig

    base = to_dict(load_toml(GenerateConfig, args.config, "generate")) if args.config else {}
    data = dict(base)
    for name in FLAG_FIELDS:
        value = getattr(args, name)
        if value is not None:
            data[name] = value
    if args.splits is not None:
        data["splits"] = list(args.splits)
    options = dict(data.get("options", {}))
    options.update(parse_key_values(args.option))
    if args.scenario is not None:
        options["scenario"] = args.scenario
    data["options"] = options
    data["overwrite"] = bool(args.overwrite or data.get("overwrite", False))
    if "out" not in data or not data["out"]:
        raise ConfigError("generate: field 'out' missing: pass --out DIR (or set out in the [generate] table)")
    return from_dict(GenerateConfig, data, str(args.config) if args.config else "xionet-sim generate")


def cmd_generate(args: argparse.Namespace) -> int:
    from ..sim.generate import generate, last_run

    config = build_config(args)
    store = generate(config, progress=not args.no_progress)
    run = last_run(store.root)
    summary = store.summary()
    for name, detail in sorted(run.get("damaged_files", {}).items()):
        print(f"damaged: {name}: {detail}; generated again")
    print(f"{store.root}: {run.get('generated', 0)} generated, {run.get('skipped', 0)} skipped, {run.get('failed', 0)} failed; "
          f"{summary['sequences']} sequences, {summary['hours']:.3f} h")
    for split, slot in sorted(summary["by_split"].items()):
        print(f"  {split:5s} {slot['sequences']:5d} sequences {slot['hours']:8.3f} h")
    failed = store.info.get("failed", {})
    if failed:
        print(f"failed after every attempt (see {store.root}/manifest.json, info.failed): {', '.join(sorted(failed))}")
        return 1
    return 0

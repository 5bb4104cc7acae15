"""``xionet-sim train``: train a registered model on a store (from a TOML file or options)."""

from __future__ import annotations

import dataclasses


def register(subparsers) -> None:
    p = subparsers.add_parser("train", help="train a classifier, an X-IONet expert or a baseline on a dataset store")
    p.add_argument("--config", help="TOML file with a [train] table (TrainConfig fields); options below override it")
    p.add_argument("--model", help="registered model name (see 'xionet-sim models')")
    p.add_argument("--preset", help="model preset (default: cpu)")
    p.add_argument("--data", action="append", help="dataset store directory (repeatable)")
    p.add_argument("--platform", action="append", help="keep only this platform (repeatable; order = label order)")
    p.add_argument("--epochs", type=int)
    p.add_argument("--max-windows", type=int, help="random training windows per epoch (0: all)")
    p.add_argument("--batch-size", type=int)
    p.add_argument("--lr", type=float)
    p.add_argument("--seed", type=int)
    p.add_argument("--device", choices=("auto", "cpu", "cuda"))
    p.add_argument("--out", required=True, help="run directory (checkpoints, history)")
    p.add_argument("--init-from", metavar="CKPT",
                   help="start from this checkpoint's weights (same model and preset): fine-tuning")
    p.add_argument("--resume", action="store_true", help="continue the run in --out from its last.pt")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=handler)


OPTION_FIELDS = {"model": "model", "preset": "preset", "data": "data", "platform": "platforms", "epochs": "epochs",
                 "max_windows": "max_windows_per_epoch", "batch_size": "batch_size", "lr": "lr", "seed": "seed",
                 "device": "device", "init_from": "init_from"}


def config_from_args(args):
    from ..errors import ConfigError
    from ..train.config import TrainConfig, load_train_config

    base = load_train_config(args.config) if args.config else TrainConfig()
    changes = {field: getattr(args, opt) for opt, field in OPTION_FIELDS.items() if getattr(args, opt) is not None}
    if "data" in changes:
        changes["data"] = tuple(changes["data"])
    if "platforms" in changes:
        changes["platforms"] = tuple(changes["platforms"])
    try:
        config = dataclasses.replace(base, **changes)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"train options: {exc}") from None
    if not config.data:
        raise ConfigError("train: no dataset store given (--data DIR or 'data' in the [train] table of --config)")
    return config


def handler(args) -> int:
    from ..train.trainer import train

    config = config_from_args(args)
    result = train(config, args.out, resume=args.resume, progress=not args.no_progress)
    last = result.history[-1] if result.history else {}
    print(f"trained {config.model}/{config.preset}: {len(result.history)} epochs, best {result.monitor} "
          f"{result.best_score:.6g}" + (" (stopped early)" if result.stopped_early else ""))
    for key in ("val_disp_error_m", "val_coverage_3sigma", "val_accuracy"):
        if key in last:
            print(f"  last epoch {key}: {last[key]:.4f}")
    print(f"  best checkpoint: {result.checkpoint}")
    return 0

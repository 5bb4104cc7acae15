"""Checkpoints: weights plus everything needed to rebuild the model and continue training.

A checkpoint is a ``torch.save`` dict of plain data (loadable with ``weights_only=True``)::

    format, model, preset, overrides, kind, platforms, state_dict,   # enough to rebuild
    config, provenance, epoch, history, ...                           # the run's record
    optimizer, scheduler, rng, trainer                                # enough to resume

Writes go to a temporary file in the same directory and are renamed into place, so a run
killed while saving leaves the previous checkpoint intact.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch
from torch import nn

from ..data.store import atomic_path
from ..errors import ModelError
from ..models import registry

FORMAT_VERSION = 3
"""2: the state_dict holds the input standardisation (``input_norm.mean/std``, see
:mod:`xionet_sim.models.normalize`). Format 1 checkpoints load with the identity normalisation.
3: the classifier presets centre the horizontal accelerometer channels of every window
(``PlatformClassifier.center_horizontal_accel``); older classifier checkpoints were trained
without it and load with it off."""
REBUILD_KEYS = ("model", "preset", "overrides", "state_dict")


def unwrap(model: nn.Module) -> nn.Module:
    """The module inside a DistributedDataParallel / DataParallel wrapper."""
    return getattr(model, "module", model)


def save_checkpoint(path: str | Path, model: nn.Module, *, name: str, preset: str, overrides: dict[str, Any],
                    **meta: Any) -> Path:
    """Atomically write ``model``'s weights with its registry recipe and ``meta``."""
    state = {k: v.detach().cpu() for k, v in unwrap(model).state_dict().items()}
    payload = {"format": FORMAT_VERSION, "model": name, "preset": preset, "overrides": dict(overrides),
               "state_dict": state, **meta}
    path = Path(path)
    with atomic_path(path, ".pt") as tmp:
        torch.save(payload, tmp)
    return path


def read_checkpoint(path: str | Path, device: str | torch.device = "cpu") -> dict[str, Any]:
    """The raw checkpoint dict (tensors mapped to ``device``)."""
    path = Path(path)
    if not path.is_file():
        raise ModelError(f"{path}: no such checkpoint")
    try:
        payload = torch.load(path, map_location=device, weights_only=True)
    except Exception as exc:  # noqa: BLE001 -- torch raises many types for corrupt or foreign files
        raise ModelError(f"{path}: not a readable checkpoint ({_one_line(exc)})") from None
    missing = [k for k in REBUILD_KEYS if k not in payload] if isinstance(payload, dict) else list(REBUILD_KEYS)
    if missing:
        raise ModelError(f"{path}: field(s) {missing} missing: not an xionet-sim checkpoint")
    if payload.get("format", 0) > FORMAT_VERSION:
        raise ModelError(f"{path}: field 'format' is {payload['format']}, this version reads <= {FORMAT_VERSION}")
    return payload


def load_checkpoint(path: str | Path, device: str | torch.device = "cpu") -> tuple[nn.Module, dict[str, Any]]:
    """Rebuild the model from the registry, load its weights, return ``(model in eval mode, meta)``.

    ``meta`` is the checkpoint dict without ``state_dict``.
    """
    payload = read_checkpoint(path, device)
    overrides = dict(payload["overrides"])
    if payload.get("format", 0) < 3 and payload["model"] == "classifier":
        overrides.setdefault("center_horizontal_accel", False)  # as it was trained
    model = registry.build(payload["model"], payload["preset"], **overrides)
    try:
        load_weights(model, payload)
    except RuntimeError as exc:
        raise ModelError(f"{path}: field 'state_dict' does not match model '{payload['model']}' "
                         f"preset '{payload['preset']}' ({_one_line(exc)})") from None
    model.to(device).eval()
    meta = {k: v for k, v in payload.items() if k != "state_dict"}
    return model, meta


def load_weights(model: nn.Module, payload: dict[str, Any]) -> None:
    """Load ``payload["state_dict"]`` into ``model`` (strictly); a format-1 checkpoint, written
    before the input standardisation existed, keeps the model's identity ``input_norm`` buffers."""
    state = dict(payload["state_dict"])
    if payload.get("format", 0) < 2:
        for k, v in unwrap(model).state_dict().items():
            if k.startswith("input_norm."):
                state.setdefault(k, v)
    unwrap(model).load_state_dict(state)


def _one_line(exc: BaseException, limit: int = 200) -> str:
    """``Type: message`` on one line, shortened: torch's own texts run to many lines."""
    words = " ".join(str(exc).split())
    text = f"{type(exc).__name__}: {words}" if words else type(exc).__name__
    return text if len(text) <= limit else text[: limit - 3] + "..."

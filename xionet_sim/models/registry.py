"""The one table of networks: name -> factory, presets, kind and provenance.

Trainers, checkpoints, the ``models`` command and benchmarks build networks only through
:func:`build`, so a checkpoint can rebuild its network from ``(name, preset, overrides)`` and
a new model becomes available everywhere by calling :func:`register` at import time.
Model modules register themselves when imported; :func:`_load_builtin` imports them lazily on
the first look-up (the baselines package may not exist yet in a partial checkout).
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass, field

from torch import nn

from ..errors import ModelError

KINDS = ("regressor", "classifier")
REQUIRED_PRESETS = ("paper", "cpu")
BUILTIN_MODULES = (
    "xionet_sim.models.xionet",
    "xionet_sim.models.classifier",
    "xionet_sim.models.baselines",
)
"""Modules whose import registers models; a missing ``baselines`` package is tolerated."""
OPTIONAL_MODULES = frozenset({"xionet_sim.models.baselines"})


@dataclass(frozen=True)
class ModelEntry:
    name: str
    factory: Callable[..., nn.Module]
    presets: dict[str, dict] = field(hash=False)
    kind: str = "regressor"
    description: str = ""
    has_covariance: bool = False
    reference: str = ""


_REGISTRY: dict[str, ModelEntry] = {}
_loaded = False


def register(name: str, factory: Callable[..., nn.Module], presets: dict[str, dict], kind: str = "regressor",
             description: str = "", has_covariance: bool = False, reference: str = "") -> None:
    """Add a model. Re-registering the same name with the same factory is a no-op (re-imports)."""
    if kind not in KINDS:
        raise ModelError(f"model '{name}': kind {kind!r} is not one of {KINDS}")
    missing = [p for p in REQUIRED_PRESETS if p not in presets]
    if missing:
        raise ModelError(f"model '{name}': presets {missing} missing (every model needs {REQUIRED_PRESETS})")
    old = _REGISTRY.get(name)
    if old is not None and getattr(old.factory, "__qualname__", None) != getattr(factory, "__qualname__", None):
        raise ModelError(f"model '{name}' registered twice with different factories")
    _REGISTRY[name] = ModelEntry(name=name, factory=factory, presets={k: dict(v) for k, v in presets.items()},
                                 kind=kind, description=description, has_covariance=has_covariance,
                                 reference=reference)


def _load_builtin() -> None:
    global _loaded
    if _loaded:
        return
    _loaded = True
    for module in BUILTIN_MODULES:
        try:
            importlib.import_module(module)
        except ModuleNotFoundError as exc:
            if module in OPTIONAL_MODULES and exc.name == module:
                continue
            _loaded = False
            raise


def names(kind: str | None = None) -> list[str]:
    """Registered model names (sorted), optionally only those of one ``kind``."""
    _load_builtin()
    return sorted(n for n, e in _REGISTRY.items() if kind is None or e.kind == kind)


def get(name: str) -> ModelEntry:
    _load_builtin()
    try:
        return _REGISTRY[name]
    except KeyError:
        raise ModelError(f"unknown model '{name}'; known: {', '.join(sorted(_REGISTRY)) or '(none)'}") from None


def preset_kwargs(name: str, preset: str = "cpu", **overrides) -> dict:
    """The keyword arguments :func:`build` passes to the factory (preset, then overrides)."""
    entry = get(name)
    if preset not in entry.presets:
        raise ModelError(f"model '{name}': unknown preset '{preset}'; known: {', '.join(sorted(entry.presets))}")
    return {**entry.presets[preset], **overrides}


def build(name: str, preset: str = "cpu", **overrides) -> nn.Module:
    """Instantiate ``name`` with ``preset``'s arguments updated by ``overrides``, with an identity
    input standardisation (``model.input_norm``, see :mod:`xionet_sim.models.normalize`)."""
    from .normalize import attach_input_norm

    kwargs = preset_kwargs(name, preset, **overrides)
    try:
        model = get(name).factory(**kwargs)
    except TypeError as exc:
        raise ModelError(f"model '{name}' preset '{preset}': bad arguments {sorted(kwargs)} ({exc})") from None
    return attach_input_norm(model)

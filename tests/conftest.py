"""Shared fixtures: paths to the real recordings in ../shared and small synthetic sequences."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")

REPO = Path(__file__).resolve().parents[1]
TYREX = Path(os.environ.get("XIONET_TYREX", REPO.parent / "shared" / "realdata" / "tyrex"))


@pytest.fixture
def tyrex_root() -> Path:
    if not (TYREX / "datasets").is_dir():
        pytest.skip(f"Tyrex recordings not found at {TYREX} (set XIONET_TYREX or provide ../shared/realdata/tyrex)")
    return TYREX


@pytest.fixture
def fake(monkeypatch, tmp_path):
    """Register the fake simulator (helpers_fakesim) as platform 'fake'; returns a callable
    listing the calls it logged."""
    from helpers_fakesim import ENTRY_POINT

    from xionet_sim.sim import generate as gen

    monkeypatch.setitem(gen.SIMULATORS, "fake", ENTRY_POINT)
    log = tmp_path / "calls.log"
    monkeypatch.setenv("XIONET_FAKE_SIM_LOG", str(log))
    return lambda: log.read_text().split() if log.exists() else []


@pytest.fixture(scope="module")
def training_store(tmp_path_factory):
    """helpers.make_training_store, once per test module: two training sequences, one validation."""
    from helpers import make_training_store

    return make_training_store(tmp_path_factory.mktemp("data") / "store")


@pytest.fixture
def synthetic_sequence():
    from helpers import make_sequence

    return make_sequence()

"""Seeded velocity-command schedules for the quadruped controller.

A schedule is a list of held target commands (vx, vy, yaw rate; trunk frame) which is then
rate-limited (so the controller never sees a step: a step to 1.5 m/s makes a Go2 fall, a ramp
holds) and smoothed by a moving average (band-limited: no corner in the profile). The
families cover what quadruped odometry must handle (the paper's point): steady walking at
several speeds, backwards, sideways, turning on the spot, arcs, hard accelerate/brake,
stop-and-go and random manoeuvres; "mixed" concatenates blocks of all of them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError
from .robots import GaitDefaults

GRID_HZ = 100.0
"""Sampling rate of the precomputed command profile, Hz."""
SMOOTH_S = 0.3
"""Length of the moving average that rounds the ramps' corners, s."""
MIXED_BLOCK_S = (8.0, 25.0)
"""Range of the length of one family block in the "mixed" family, s."""


@dataclass(frozen=True)
class CommandLimits:
    """Command bounds and rate limits (SI units: m/s, rad/s, m/s^2, rad/s^2). The defaults are
    ``robots.GaitDefaults``' (the Go2's); a robot's own come from :meth:`from_gait` (or
    ``gait.command_limits``, which also scales them for the walk)."""

    max_vx: float = GaitDefaults.max_vx
    min_vx: float = GaitDefaults.min_vx
    max_vy: float = GaitDefaults.max_vy
    max_yaw_rate: float = GaitDefaults.max_yaw_rate
    max_accel: float = GaitDefaults.max_accel
    max_yaw_accel: float = GaitDefaults.max_yaw_accel

    @classmethod
    def from_gait(cls, gait, scale: float = 1.0) -> CommandLimits:
        return cls(gait.max_vx * scale, gait.min_vx * scale, gait.max_vy * scale, gait.max_yaw_rate * scale,
                   gait.max_accel, gait.max_yaw_accel)


class Schedule:
    """Callable ``t -> (vx, vy, yaw_rate)``; ``segments`` keeps the held targets
    ``(t_start, t_end, (vx, vy, wz))`` and :meth:`steady` says where the command is settled."""

    def __init__(self, family: str, segments: list[tuple[float, float, tuple[float, float, float]]],
                 duration: float, limits: CommandLimits):
        self.family = family
        self.segments = segments
        self.duration = duration
        self.limits = limits
        n = int(np.ceil(duration * GRID_HZ)) + 1
        self.t = np.arange(n) / GRID_HZ
        target = np.zeros((n, 3))
        for t0, t1, cmd in segments:
            target[(self.t >= t0) & (self.t < t1)] = cmd
        self.target = target
        rates = np.array([limits.max_accel, limits.max_accel, limits.max_yaw_accel]) / GRID_HZ
        value = np.zeros((n, 3))
        for k in range(1, n):
            value[k] = value[k - 1] + np.clip(target[k] - value[k - 1], -rates, rates)
        width = max(round(SMOOTH_S * GRID_HZ), 1)
        kernel = np.ones(width) / width
        padded = np.concatenate([np.repeat(value[:1], width, 0), value, np.repeat(value[-1:], width, 0)])
        smooth = np.stack([np.convolve(padded[:, j], kernel, mode="same") for j in range(3)], axis=1)
        self.values = smooth[width:-width]

    def __call__(self, t: float) -> np.ndarray:
        k = min(max(int(t * GRID_HZ), 0), len(self.t) - 1)
        return self.values[k]

    def steady(self, t: np.ndarray, settle_s: float = 2.0, tol: float = 1e-9) -> np.ndarray:
        """True where the command has been constant (equal to its target) for ``settle_s``."""
        k = np.clip((np.asarray(t) * GRID_HZ).astype(int), 0, len(self.t) - 1)
        const = np.all(np.abs(self.values - self.target) < tol, axis=1)
        run = np.zeros(len(const))
        for i in range(1, len(const)):
            run[i] = run[i - 1] + 1.0 / GRID_HZ if const[i] and const[i - 1] else 0.0
        return run[k] >= settle_s


# ---- families ------------------------------------------------------------------------------

def _hold(rng, lo, hi):
    return float(rng.uniform(lo, hi))


def _sign(rng):
    return 1.0 if rng.random() < 0.5 else -1.0


def _segments(rng, duration, length, make):
    """Consecutive segments of random ``length`` (lo, hi) s, each with the command ``make(rng, i)``."""
    out, t, i = [], 0.0, 0
    while t < duration:
        dt = _hold(rng, *length)
        out.append((t, min(t + dt, duration + 1.0), tuple(float(c) for c in make(rng, i))))
        t += dt
        i += 1
    return out


def _forward(rng, lim, duration):
    speeds = np.linspace(0.25, lim.max_vx, 5)
    return _segments(rng, duration, (6.0, 15.0), lambda r, i: (r.choice(speeds), 0.0, 0.0))


def _backward(rng, lim, duration):
    return _segments(rng, duration, (5.0, 12.0), lambda r, i: (_hold(r, lim.min_vx, 0.2 * lim.min_vx), 0.0, 0.0))


def _lateral(rng, lim, duration):
    return _segments(rng, duration, (4.0, 10.0), lambda r, i: (0.0, (-1.0) ** i * _hold(r, 0.3, 1.0) * lim.max_vy, 0.0))


def _turn(rng, lim, duration):
    return _segments(rng, duration, (4.0, 10.0), lambda r, i: (0.0, 0.0, _sign(r) * _hold(r, 0.25, 1.0) * lim.max_yaw_rate))


def _arc(rng, lim, duration):
    return _segments(rng, duration, (5.0, 12.0), lambda r, i: (
        _hold(r, 0.2, 0.7) * lim.max_vx, 0.0, _sign(r) * _hold(r, 0.15, 0.6) * lim.max_yaw_rate))


def _accel_brake(rng, lim, duration):
    # alternate short holds at speed (forward or backward) with hard stops
    def make(r, i):
        if i % 2:
            return (0.0, 0.0, 0.0)
        return (_hold(r, 0.6, 1.0) * lim.max_vx if r.random() < 0.75 else _hold(r, 0.5, 1.0) * lim.min_vx, 0.0, 0.0)
    return _segments(rng, duration, (1.5, 4.0), make)


def _stop_and_go(rng, lim, duration):
    def make(r, i):
        if i % 2:
            return (0.0, 0.0, 0.0)
        return (_hold(r, 0.2, 0.7) * lim.max_vx, _hold(r, -0.3, 0.3) * lim.max_vy, _hold(r, -0.3, 0.3) * lim.max_yaw_rate)
    return _segments(rng, duration, (1.0, 6.0), make)


def _random(rng, lim, duration):
    def make(r, i):
        vx = _hold(r, lim.min_vx, lim.max_vx) * 0.8
        vy = _hold(r, -lim.max_vy, lim.max_vy) * 0.7
        wz = _hold(r, -lim.max_yaw_rate, lim.max_yaw_rate) * 0.7
        return (vx, vy, wz) if r.random() > 0.1 else (0.0, 0.0, 0.0)
    return _segments(rng, duration, (0.8, 4.0), make)


def _stand(rng, lim, duration):
    return [(0.0, duration + 1.0, (0.0, 0.0, 0.0))]


_FAMILIES = {
    "forward": _forward,
    "backward": _backward,
    "lateral": _lateral,
    "turn_in_place": _turn,
    "arc": _arc,
    "accel_brake": _accel_brake,
    "stop_and_go": _stop_and_go,
    "random": _random,
    "stand": _stand,
}
MOTION_FAMILIES = tuple(k for k in _FAMILIES if k != "stand")


def _mixed(rng, lim, duration):
    out, t = [], 0.0
    while t < duration:
        length = min(_hold(rng, *MIXED_BLOCK_S), duration - t + 1.0)
        family = str(rng.choice(MOTION_FAMILIES))
        for t0, t1, cmd in _FAMILIES[family](rng, lim, length):
            if t0 < length:
                out.append((t + t0, t + min(t1, length), cmd))
        t += length
    return out


_FAMILIES["mixed"] = _mixed


def list_families() -> tuple[str, ...]:
    """Names accepted by :func:`make_schedule` ("mixed" is the generator's default)."""
    return tuple(_FAMILIES)


def make_schedule(family: str, duration: float, rng: np.random.Generator, limits: CommandLimits | None = None,
                  lead_in_s: float = 0.0) -> Schedule:
    """A seeded command schedule of ``duration`` seconds from one family, after ``lead_in_s``
    seconds of standing (the family's segments are drawn for the rest and shifted, so the
    random draws do not depend on the lead-in)."""
    if family not in _FAMILIES:
        raise ConfigError(f"field 'scenario': unknown scenario family '{family}', expected one of {list_families()}")
    if not duration > 0:
        raise ConfigError(f"field 'duration': expected a positive number of seconds, got {duration}")
    if not 0.0 <= lead_in_s < duration:
        raise ConfigError(f"field 'lead_in_s': expected seconds in [0, duration {duration}), got {lead_in_s}")
    lim = limits or CommandLimits()
    lead = float(lead_in_s)
    segments = [(t0 + lead, t1 + lead, cmd) for t0, t1, cmd in _FAMILIES[family](rng, lim, float(duration) - lead)]
    if lead > 0:
        segments.insert(0, (0.0, lead, (0.0, 0.0, 0.0)))
    return Schedule(family, segments, float(duration), lim)

"""Small building blocks for composing MuJoCo models through ``mujoco.MjSpec`` (no MJCF text edits).

The quadruped scenes (:mod:`xionet_sim.sim.robots`) and the phone-carrying humanoid
(:mod:`xionet_sim.sim.humanoid`) are put together from MJCF files parsed into specs, with the
instruments (IMU sites and their sensors) and the per-episode properties set on the spec before
it is compiled. This module holds what both use: sensors on a site, and attaching a robot into a
scene so that its names and physics options are kept.
"""

from __future__ import annotations

import contextlib
import warnings
from collections.abc import Iterable

import mujoco

EMPTY_PREFIX_WARNING = "Attaching a spec with an empty prefix"
"""MuJoCo's warning on an attach without a name prefix: it concerns saving the composed spec as
MJCF (names could clash), which this project never does; the robot keeps its names because the
registry, the controller and the recorders address bodies, sites and sensors by them."""


def add_site_sensors(spec: mujoco.MjSpec, site: str, sensors: Iterable[tuple[str, mujoco.mjtSensor]]) -> None:
    """Append one sensor per ``(name, type)`` on ``site`` (accelerometer, gyro, touch, frame
    sensors: all read a site), in the order given: that order is the ``sensordata`` layout."""
    for name, kind in sensors:
        spec.add_sensor(name=name, type=kind, objtype=mujoco.mjtObj.mjOBJ_SITE, objname=site)


@contextlib.contextmanager
def _empty_prefix_notice_silenced():
    """Drop MuJoCo's empty-prefix notice (printed by the C library at attach time, raised again
    as a Python warning at compile time); every other MuJoCo warning still reaches the caller."""
    other: list[str] = []
    previous = mujoco.get_mju_user_warning()

    def keep(message: str) -> None:
        if not message.startswith(EMPTY_PREFIX_WARNING):
            other.append(message)

    mujoco.set_mju_user_warning(keep)
    try:
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message=EMPTY_PREFIX_WARNING, category=UserWarning)
            yield
    finally:
        mujoco.set_mju_user_warning(previous)
        for message in other:
            warnings.warn(f"MuJoCo: {message}", stacklevel=3)


def attach_at_world(scene: mujoco.MjSpec, child: mujoco.MjSpec) -> mujoco.MjsFrame:
    """Attach ``child``'s world body contents to ``scene``'s world body through an identity frame,
    without a name prefix, and adopt ``child``'s simulation options (``<option>``: timestep,
    integrator, cone), which an attach would otherwise drop in favour of the scene's defaults.
    Returns the frame the child hangs from."""
    scene.option = child.option
    frame = scene.worldbody.add_frame()
    with _empty_prefix_notice_silenced():
        scene.attach(child, prefix="", frame=frame)
    return frame


def compile_spec(spec: mujoco.MjSpec) -> mujoco.MjModel:
    """``spec.compile()`` for a spec composed by :func:`attach_at_world` (ValueError on failure)."""
    with _empty_prefix_notice_silenced():
        return spec.compile()

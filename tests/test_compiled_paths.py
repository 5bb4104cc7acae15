"""Code that numba compiles when it is installed (the ``fast`` extra) runs as plain Python
without it: the same source must give the same numbers both ways."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from xionet_sim._numba import HAVE_NUMBA
from xionet_sim.sim import gait, orientation_filter
from xionet_sim.sim.quadruped import Simulator, simulate_sequence
from xionet_sim.sim.robots import SceneParams

needs_numba = pytest.mark.skipif(not HAVE_NUMBA, reason="numba not installed (optional 'fast' extra)")


@needs_numba
def test_leg_kernel_compiled_equals_interpreted():
    sim = Simulator.build("go2", SceneParams("flat"))
    sim.reset()
    c, phys = sim.controller, sim.phys
    rng = np.random.default_rng(0)
    for _ in range(50):
        stance = tuple(bool(b) for b in rng.random(4) < 0.5)
        ph = tuple(float(v) for v in rng.random(4))
        tg0, lift0 = c.nominal + rng.normal(0, 0.02, (4, 3)), c.nominal + rng.normal(0, 0.02, (4, 3))
        vx, vy, wz = rng.normal(0, 0.5, 3)
        scal = [vx, vy, wz, 0.005, 0.1, c.height, 0.02, -0.01, 0.08, 0.01, -0.02, 0.5, 0.08, 0.05,
                sim.spec.thigh_length, sim.spec.calf_length, 0.05, -0.03, 0.998, float(rng.choice([0.0, 40.0])),
                float(rng.choice([0.0, 0.0075]))]  # load feed-forward off/on, stance bob off/on
        outs = []
        for fn in (gait._legs, gait._legs.py_func):
            tg, lift, ctrl = tg0.copy(), lift0.copy(), np.zeros_like(phys.data.ctrl)
            fn(stance, ph, tg, lift, c.nominal, c.hips, c.abd, c.knee, phys.actuator_kp(), ctrl, phys.actuator_ids,
               *scal)
            outs.append((ctrl, tg))
        np.testing.assert_array_equal(outs[0][0], outs[1][0])
        np.testing.assert_array_equal(outs[0][1], outs[1][1])
        assert np.all(np.isfinite(outs[0][0])) and np.any(outs[0][0] != 0)


@needs_numba
def test_control_tick_compiled_equals_interpreted():
    """Every tick of 3.5 s of walk, stop and freeze (touchdowns, lift-offs, the idle stand):
    the interpreted tick from the same state gives the same state and joint targets."""
    import mujoco

    sim = Simulator.build("go2", SceneParams("flat"))
    sim.reset()
    c, phys = sim.controller, sim.phys
    m, d = phys.model, phys.data
    names = ("_clock", "command", "v_filt", "integral", "level", "in_stance", "targets", "lift")
    saw_stand = saw_walk = False
    for k in range(700):
        target = np.array([0.5, 0.1, 0.3]) if k < 300 else np.zeros(3)
        views = phys.controller_views()
        state = [getattr(c, n).copy() for n in names]
        ctrl = views[6].copy()
        gait._tick.py_func(target, 0.005, c._par, *state, c.nominal, c.hips, c.abd, c.knee, c._kp, *views[:6],
                                ctrl, views[7])
        c.update(phys, target, 0.005)
        for n, ref in zip(names, state):
            np.testing.assert_array_equal(getattr(c, n), ref, err_msg=n)
        np.testing.assert_array_equal(views[6], ctrl)
        saw_stand |= k > 300 and c.standing
        saw_walk |= not c.standing
        mujoco.mj_step(m, d, sim.substeps)
    assert saw_walk and saw_stand


@needs_numba
def test_mahony_loop_compiled_equals_interpreted():
    rng = np.random.default_rng(1)
    n = 500
    dts = np.full(n - 1, 0.005)
    gyro, accel = rng.normal(0, 1, (n, 3)), rng.normal(0, 1, (n, 3)) + [0, 0, 9.81]
    accel[7] = 0.0  # no accelerometer correction at a zero reading
    for tau in (0.0, 2.0):  # instantaneous and world-averaged gravity reference
        args = (9.81, 0.15 * 9.81, 0.6, 0.01, 0.05, tau)
        a, b = np.zeros((n, 4)), np.zeros((n, 4))
        orientation_filter._mahony_loop(dts, gyro, accel, 1.0, 0.0, 0.0, 0.0, *args, a)
        orientation_filter._mahony_loop.py_func(dts.tolist(), gyro.tolist(), accel.tolist(), 1.0, 0.0, 0.0, 0.0, *args, b)
        np.testing.assert_array_equal(a[1:], b[1:])


_CHILD = r"""
import json, sys
import numpy as np
from xionet_sim._numba import HAVE_NUMBA
from xionet_sim.filter import synthetic
from xionet_sim.filter.runner import GroundTruthSource, InitialState, run_filter
from xionet_sim.sim.quadruped import simulate_sequence
seq = simulate_sequence("go2", 2.0, 4, "mems", {"terrain": "flat", "gait": "trot"})
tr = synthetic.random_walk(5.0, seed=1)
res = run_filter(tr.t, tr.gyro, tr.accel, GroundTruthSource(tr.p, 0.02, seed=0, q=tr.q), None,
                 InitialState.from_ground_truth(tr.t, tr.p, tr.q, tr.v))
json.dump({"numba": HAVE_NUMBA, "gt_p": seq.gt_p.tolist(), "device_q": seq.device_q.tolist(),
           "filter_p": res.p.tolist()}, sys.stdout)
"""


def _child(no_numba: bool) -> dict:
    env = dict(os.environ)
    env.pop("XIONET_SIM_NO_NUMBA", None)
    if no_numba:
        env["XIONET_SIM_NO_NUMBA"] = "1"
    out = subprocess.run([sys.executable, "-c", _CHILD], env=env, capture_output=True, text=True, check=True)
    return json.loads(out.stdout)


@pytest.mark.slow
def test_without_numba_everything_runs_and_agrees():
    """``XIONET_SIM_NO_NUMBA=1``: the simulator (controller legs, onboard attitude filter) and
    the EKF run interpreted; the results agree with the compiled run."""
    plain = _child(no_numba=True)
    assert plain["numba"] is False
    ref = simulate_sequence("go2", 2.0, 4, "mems", {"terrain": "flat", "gait": "trot"})
    np.testing.assert_allclose(plain["gt_p"], ref.gt_p, rtol=0, atol=1e-9)
    np.testing.assert_allclose(plain["device_q"], ref.device_q, rtol=0, atol=1e-9)
    if HAVE_NUMBA:
        fast = _child(no_numba=False)
        np.testing.assert_allclose(plain["filter_p"], fast["filter_p"], rtol=0, atol=1e-8)

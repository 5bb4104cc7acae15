"""Trial behind docs/dependencies.md: dm-control's mjcf (attach a phone with an IMU to the Go2) and
suite, against mujoco's own MjSpec doing the same attachment. Not part of the package.

    pip install dm-control==1.0.50                  # with mujoco 4.1.0: Physics fails (flex_solmix)
    python3 -m venv /tmp/venv-dmc && /tmp/venv-dmc/bin/pip install dm-control==1.0.50 "mujoco<4"
    MUJOCO_GL=egl python docs/trials/dm_control_mjcf.py
"""

import time
from pathlib import Path

import mujoco
import numpy as np

GO2 = Path(__file__).resolve().parents[2] / "xionet_sim" / "assets" / "go2.xml"
print("mujoco", mujoco.__version__)

# mujoco's own MjSpec (no new dependency)
t0 = time.perf_counter()
spec = mujoco.MjSpec.from_file(str(GO2))
phone = mujoco.MjSpec()
body = phone.worldbody.add_body(name="phone_body")
body.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.035, 0.075, 0.004], mass=0.2)
body.add_site(name="imu")
phone.add_sensor(name="phone_accel", type=mujoco.mjtSensor.mjSENS_ACCELEROMETER, objtype=mujoco.mjtObj.mjOBJ_SITE, objname="imu")
spec.site("phone_mount").attach_body(phone.body("phone_body"), "phone/", "")
model = spec.compile()
data = mujoco.MjData(model)
mujoco.mj_step(model, data)
print(f"MjSpec attach + compile + step: {time.perf_counter() - t0:.3f} s; "
      f"phone accel {np.round(data.sensor('phone/phone_accel').data, 3)}")

from dm_control import mjcf, suite

t0 = time.perf_counter()
robot = mjcf.from_path(str(GO2))
part = mjcf.RootElement(model="phone")
pb = part.worldbody.add("body", name="phone_body")
pb.add("geom", type="box", size=[0.035, 0.075, 0.004], mass=0.2)
pb.add("site", name="imu", size=[0.005])
part.sensor.add("accelerometer", name="phone_accel", site="imu")
robot.find("site", "phone_mount").attach(part)
try:
    physics = mjcf.Physics.from_mjcf_model(robot)
    physics.step()
    print(f"dm_control mjcf attach + Physics + step: {time.perf_counter() - t0:.3f} s; "
          f"phone accel {np.round(physics.named.data.sensordata['phone/phone_accel'], 3)}")
except Exception as exc:  # noqa: BLE001 - a trial reports what fails
    print(f"dm_control mjcf.Physics: {type(exc).__name__}: {exc}")
    m = mujoco.MjModel.from_xml_string(robot.to_xml_string(), robot.get_assets())
    print(f"  (its XML compiles with plain mujoco: nsensor {m.nsensor})")
try:
    t0 = time.perf_counter()
    env = suite.load("quadruped", "walk", task_kwargs={"random": 0})
    env.reset()
    for _ in range(10):
        env.step(np.zeros(env.action_spec().shape))
    print(f"dm_control suite quadruped/walk: load + reset + 10 steps {time.perf_counter() - t0:.2f} s")
except Exception as exc:  # noqa: BLE001
    print(f"dm_control suite: {type(exc).__name__}: {exc}")

"""Trial behind docs/dependencies.md: pytorch-kinematics forward kinematics of the project's robots
against MuJoCo's mj_kinematics (agreement and CPU time). Not part of the package.

    pip install pytorch-kinematics==0.10.0     # a scratch venv with this project installed
    OMP_NUM_THREADS=1 python docs/trials/pytorch_kinematics_fk.py [--patch]

``--patch`` works around pytorch-kinematics 0.10.0 on mujoco 4 (its MJCF joint-type map is keyed
by ``mjtJoint`` members, mujoco 4 returns ``np.int32``: KeyError without it).
"""

import sys
import time
from pathlib import Path

import mujoco
import numpy as np
import pytorch_kinematics as pk
import pytorch_kinematics.mjcf as pk_mjcf
import torch

torch.set_num_threads(1)
ASSETS = Path(__file__).resolve().parents[2] / "xionet_sim" / "assets"
if "--patch" in sys.argv:
    pk_mjcf.JOINT_TYPE_MAP = {int(k): v for k, v in pk_mjcf.JOINT_TYPE_MAP.items()}


def build(xml: str, model: mujoco.MjModel):
    try:
        return pk.build_chain_from_mjcf(xml), None
    except Exception as exc:  # noqa: BLE001 - a trial reports what fails
        print(f"  from the world body: {type(exc).__name__}: {exc}")
    free = [i for i in range(model.njnt) if model.jnt_type[i] == mujoco.mjtJoint.mjJNT_FREE]
    if not free:
        return None, None
    root = model.body(model.jnt_bodyid[free[0]]).name
    try:
        return pk.build_chain_from_mjcf(xml, body=root), root
    except Exception as exc:  # noqa: BLE001
        print(f"  from the floating body {root!r}: {type(exc).__name__}: {exc}")
        return None, None


for name in ("go2.xml", "anymal.xml", "humanoid.xml"):
    print(f"== {name}")
    xml = (ASSETS / name).read_text()
    model = mujoco.MjModel.from_xml_string(xml)
    data = mujoco.MjData(model)
    chain, root = build(xml, model)
    if chain is None:
        continue
    chain = chain.to(dtype=torch.float64)
    joints = chain.get_joint_parameter_names()
    sites = [model.site(i).name for i in range(model.nsite)]
    rng = np.random.default_rng(0)
    lo = np.array([model.joint(j).range[0] for j in joints])
    hi = np.array([model.joint(j).range[1] for j in joints])
    for batch in (1, 64, 1024, 16384):
        q = lo + (hi - lo) * rng.uniform(size=(batch, len(joints)))
        qpos = np.tile(model.qpos0, (batch, 1))
        qpos[:, 0:7] = [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]  # free root at the origin (pk has no floating base)
        for j, jn in enumerate(joints):
            qpos[:, model.jnt_qposadr[model.joint(jn).id]] = q[:, j]
        out = np.empty((batch, model.nsite, 3))
        t0 = time.perf_counter()
        for k in range(batch):
            data.qpos[:] = qpos[k]
            mujoco.mj_kinematics(model, data)
            out[k] = data.site_xpos
        t_mj = time.perf_counter() - t0
        qt = torch.tensor(q)
        chain.forward_kinematics(qt)
        t0 = time.perf_counter()
        tf = chain.forward_kinematics(qt)
        t_pk = time.perf_counter() - t0
        root_pk = tf[root].get_matrix()[:, :3, 3].numpy()
        p_pk = np.stack([tf[s].get_matrix()[:, :3, 3].numpy() - root_pk for s in sites], axis=1)
        err = np.abs(p_pk - out).max()
        print(f"  B={batch:6d}: max |pk - mujoco| {err:.1e} m over {len(sites)} sites; mujoco {t_mj / batch * 1e6:6.1f} us/config,"
              f" pk float64 {t_pk / batch * 1e6:7.1f} us/config")

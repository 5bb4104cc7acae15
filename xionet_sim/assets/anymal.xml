<!--
  An ANYmal-sized quadruped written for xionet-sim (not ANYbotics' model): 35 kg trunk, 50 kg in
  total, hips at +-0.277 m (x) / +-0.116 m (y), a 0.09 m hip-to-thigh lateral offset, 0.30 m
  thigh and 0.33 m shank, position-controlled joints (80 N m limit, ANYdrive-like).
  Knees in the "X" configuration: front knees bend backwards (calf angle negative), hind knees
  forwards (calf angle positive). Joint axes as in go2.xml (hip about +x, thigh/calf about +y).
  Mechanics only: the IMU site (near the trunk centre), the phone mount (on the top cover), the
  trunk-origin site and every sensor are added by xionet_sim.sim.robots.instrument at the poses
  in the robot's RobotSpec; the ground is a scene file the robot is attached to (robots.compose).
-->
<mujoco model="anymal">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.001" integrator="Euler" cone="pyramidal"/>

  <default>
    <joint damping="0" armature="0.05" frictionloss="0.1"/>
    <geom contype="0" conaffinity="0" rgba="0.85 0.35 0.1 1"/>
    <position kp="600" kv="12.3" forcerange="-80 80"/>
    <default class="foot">
      <geom type="sphere" size="0.03" contype="1" conaffinity="0" condim="3" friction="0.8 0.02 0.01" rgba="0.1 0.1 0.1 1"/>
    </default>
  </default>

  <worldbody>
    <body name="trunk" pos="0 0 0.55">
      <freejoint name="root"/>
      <inertial pos="0 0 0" mass="35.0" diaginertia="0.19 1.12 1.17"/>
      <geom name="trunk" type="box" size="0.3 0.1 0.08" contype="1" rgba="0.2 0.2 0.22 1"/>
      <body name="payload" pos="0 0 0.09">
        <inertial pos="0 0 0" mass="0.001" diaginertia="1e-7 1e-7 1e-7"/>
      </body>

      <body name="LF_hip" pos="0.277 0.116 0">
        <inertial pos="0 0.05 0" mass="1.8" diaginertia="0.003 0.004 0.003"/>
        <joint name="LF_hip_joint" axis="1 0 0" range="-0.7 0.7"/>
        <geom type="cylinder" size="0.06 0.04" quat="0.7071068 0.7071068 0 0"/>
        <body name="LF_thigh" pos="0 0.09 0">
          <inertial pos="0 0 -0.08" mass="1.5" diaginertia="0.016 0.016 0.002"/>
          <joint name="LF_thigh_joint" axis="0 1 0" range="-2.0 2.0"/>
          <geom type="capsule" fromto="0 0 0 0 0 -0.3" size="0.035"/>
          <body name="LF_calf" pos="0 0 -0.3">
            <inertial pos="0 0 -0.12" mass="0.35" diaginertia="0.004 0.004 0.0002"/>
            <joint name="LF_calf_joint" axis="0 1 0" range="-2.7 -0.4"/>
            <geom type="capsule" fromto="0 0 0 0 0 -0.3" size="0.02"/>
            <geom name="LF_foot" class="foot" pos="0 0 -0.33" mass="0.1"/>
            <site name="LF_foot" pos="0 0 -0.33" size="0.04"/>
          </body>
        </body>
      </body>
      <body name="RF_hip" pos="0.277 -0.116 0">
        <inertial pos="0 -0.05 0" mass="1.8" diaginertia="0.003 0.004 0.003"/>
        <joint name="RF_hip_joint" axis="1 0 0" range="-0.7 0.7"/>
        <geom type="cylinder" size="0.06 0.04" quat="0.7071068 0.7071068 0 0"/>
        <body name="RF_thigh" pos="0 -0.09 0">
          <inertial pos="0 0 -0.08" mass="1.5" diaginertia="0.016 0.016 0.002"/>
          <joint name="RF_thigh_joint" axis="0 1 0" range="-2.0 2.0"/>
          <geom type="capsule" fromto="0 0 0 0 0 -0.3" size="0.035"/>
          <body name="RF_calf" pos="0 0 -0.3">
            <inertial pos="0 0 -0.12" mass="0.35" diaginertia="0.004 0.004 0.0002"/>
            <joint name="RF_calf_joint" axis="0 1 0" range="-2.7 -0.4"/>
            <geom type="capsule" fromto="0 0 0 0 0 -0.3" size="0.02"/>
            <geom name="RF_foot" class="foot" pos="0 0 -0.33" mass="0.1"/>
            <site name="RF_foot" pos="0 0 -0.33" size="0.04"/>
          </body>
        </body>
      </body>
      <body name="LH_hip" pos="-0.277 0.116 0">
        <inertial pos="0 0.05 0" mass="1.8" diaginertia="0.003 0.004 0.003"/>
        <joint name="LH_hip_joint" axis="1 0 0" range="-0.7 0.7"/>
        <geom type="cylinder" size="0.06 0.04" quat="0.7071068 0.7071068 0 0"/>
        <body name="LH_thigh" pos="0 0.09 0">
          <inertial pos="0 0 -0.08" mass="1.5" diaginertia="0.016 0.016 0.002"/>
          <joint name="LH_thigh_joint" axis="0 1 0" range="-2.0 2.0"/>
          <geom type="capsule" fromto="0 0 0 0 0 -0.3" size="0.035"/>
          <body name="LH_calf" pos="0 0 -0.3">
            <inertial pos="0 0 -0.12" mass="0.35" diaginertia="0.004 0.004 0.0002"/>
            <joint name="LH_calf_joint" axis="0 1 0" range="0.4 2.7"/>
            <geom type="capsule" fromto="0 0 0 0 0 -0.3" size="0.02"/>
            <geom name="LH_foot" class="foot" pos="0 0 -0.33" mass="0.1"/>
            <site name="LH_foot" pos="0 0 -0.33" size="0.04"/>
          </body>
        </body>
      </body>
      <body name="RH_hip" pos="-0.277 -0.116 0">
        <inertial pos="0 -0.05 0" mass="1.8" diaginertia="0.003 0.004 0.003"/>
        <joint name="RH_hip_joint" axis="1 0 0" range="-0.7 0.7"/>
        <geom type="cylinder" size="0.06 0.04" quat="0.7071068 0.7071068 0 0"/>
        <body name="RH_thigh" pos="0 -0.09 0">
          <inertial pos="0 0 -0.08" mass="1.5" diaginertia="0.016 0.016 0.002"/>
          <joint name="RH_thigh_joint" axis="0 1 0" range="-2.0 2.0"/>
          <geom type="capsule" fromto="0 0 0 0 0 -0.3" size="0.035"/>
          <body name="RH_calf" pos="0 0 -0.3">
            <inertial pos="0 0 -0.12" mass="0.35" diaginertia="0.004 0.004 0.0002"/>
            <joint name="RH_calf_joint" axis="0 1 0" range="0.4 2.7"/>
            <geom type="capsule" fromto="0 0 0 0 0 -0.3" size="0.02"/>
            <geom name="RH_foot" class="foot" pos="0 0 -0.33" mass="0.1"/>
            <site name="RH_foot" pos="0 0 -0.33" size="0.04"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <position name="LF_hip" joint="LF_hip_joint"/>
    <position name="LF_thigh" joint="LF_thigh_joint"/>
    <position name="LF_calf" joint="LF_calf_joint"/>
    <position name="RF_hip" joint="RF_hip_joint"/>
    <position name="RF_thigh" joint="RF_thigh_joint"/>
    <position name="RF_calf" joint="RF_calf_joint"/>
    <position name="LH_hip" joint="LH_hip_joint"/>
    <position name="LH_thigh" joint="LH_thigh_joint"/>
    <position name="LH_calf" joint="LH_calf_joint"/>
    <position name="RH_hip" joint="RH_hip_joint"/>
    <position name="RH_thigh" joint="RH_thigh_joint"/>
    <position name="RH_calf" joint="RH_calf_joint"/>
  </actuator>
</mujoco>

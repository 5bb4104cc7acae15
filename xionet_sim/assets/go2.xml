<!--
  A Go2-sized quadruped written for xionet-sim (not Unitree's model): 15 kg trunk, 22.2 kg in
  total, hips at +-0.19 m (x) / +-0.05 m (y), a 0.0955 m hip-to-thigh lateral offset, 0.213 m
  thigh and calf, position-controlled joints with the real robot's torque limits.
  Joint conventions (used by xionet_sim.sim.quadruped's inverse kinematics): hip abduction
  about +x, thigh and calf pitch about +y; positive thigh angle swings the foot backwards; the
  knee bends backwards (calf angle negative).
  Mechanics only: the IMU site (where the robot's own IMU sits), the phone mount (a phone lying on
  the back plate), the trunk-origin site and every sensor are added by
  xionet_sim.sim.robots.instrument at the poses in the robot's RobotSpec; the ground (plane,
  height field or slope) is a scene file the robot is attached to (robots.compose).
-->
<mujoco model="go2">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.001" integrator="Euler" cone="pyramidal"/>

  <default>
    <joint damping="0" armature="0.01" frictionloss="0.05"/>
    <geom contype="0" conaffinity="0" rgba="0.25 0.25 0.28 1"/>
    <position kp="150" kv="3.1" forcerange="-23.7 23.7"/>
    <default class="foot">
      <geom type="sphere" size="0.022" contype="1" conaffinity="0" condim="3" friction="0.8 0.02 0.01" rgba="0.1 0.1 0.1 1"/>
    </default>
    <default class="calf_act">
      <position forcerange="-45.4 45.4"/>
    </default>
  </default>

  <worldbody>
    <body name="trunk" pos="0 0 0.31">
      <freejoint name="root"/>
      <inertial pos="0 0 0" mass="15.0" diaginertia="0.03 0.16 0.18"/>
      <geom name="trunk" type="box" size="0.19 0.047 0.057" contype="1" rgba="0.8 0.8 0.82 1"/>
      <body name="payload" pos="0 0 0.06">
        <inertial pos="0 0 0" mass="0.001" diaginertia="1e-7 1e-7 1e-7"/>
      </body>

      <body name="FL_hip" pos="0.19 0.05 0">
        <inertial pos="0 0.03 0" mass="0.55" diaginertia="0.0005 0.0007 0.0005"/>
        <joint name="FL_hip_joint" axis="1 0 0" range="-0.9 0.9"/>
        <geom type="cylinder" size="0.045 0.02" quat="0.7071068 0.7071068 0 0"/>
        <body name="FL_thigh" pos="0 0.0955 0">
          <inertial pos="0 0 -0.03" mass="1.0" diaginertia="0.005 0.005 0.001"/>
          <joint name="FL_thigh_joint" axis="0 1 0" range="-1.6 3.5"/>
          <geom type="capsule" fromto="0 0 0 0 0 -0.213" size="0.022"/>
          <body name="FL_calf" pos="0 0 -0.213">
            <inertial pos="0 0 -0.1" mass="0.2" diaginertia="0.0012 0.0012 0.00005"/>
            <joint name="FL_calf_joint" axis="0 1 0" range="-2.7 -0.5"/>
            <geom type="capsule" fromto="0 0 0 0 0 -0.19" size="0.012"/>
            <geom name="FL_foot" class="foot" pos="0 0 -0.213" mass="0.05"/>
            <site name="FL_foot" pos="0 0 -0.213" size="0.03"/>
          </body>
        </body>
      </body>

      <body name="FR_hip" pos="0.19 -0.05 0">
        <inertial pos="0 -0.03 0" mass="0.55" diaginertia="0.0005 0.0007 0.0005"/>
        <joint name="FR_hip_joint" axis="1 0 0" range="-0.9 0.9"/>
        <geom type="cylinder" size="0.045 0.02" quat="0.7071068 0.7071068 0 0"/>
        <body name="FR_thigh" pos="0 -0.0955 0">
          <inertial pos="0 0 -0.03" mass="1.0" diaginertia="0.005 0.005 0.001"/>
          <joint name="FR_thigh_joint" axis="0 1 0" range="-1.6 3.5"/>
          <geom type="capsule" fromto="0 0 0 0 0 -0.213" size="0.022"/>
          <body name="FR_calf" pos="0 0 -0.213">
            <inertial pos="0 0 -0.1" mass="0.2" diaginertia="0.0012 0.0012 0.00005"/>
            <joint name="FR_calf_joint" axis="0 1 0" range="-2.7 -0.5"/>
            <geom type="capsule" fromto="0 0 0 0 0 -0.19" size="0.012"/>
            <geom name="FR_foot" class="foot" pos="0 0 -0.213" mass="0.05"/>
            <site name="FR_foot" pos="0 0 -0.213" size="0.03"/>
          </body>
        </body>
      </body>

      <body name="RL_hip" pos="-0.19 0.05 0">
        <inertial pos="0 0.03 0" mass="0.55" diaginertia="0.0005 0.0007 0.0005"/>
        <joint name="RL_hip_joint" axis="1 0 0" range="-0.9 0.9"/>
        <geom type="cylinder" size="0.045 0.02" quat="0.7071068 0.7071068 0 0"/>
        <body name="RL_thigh" pos="0 0.0955 0">
          <inertial pos="0 0 -0.03" mass="1.0" diaginertia="0.005 0.005 0.001"/>
          <joint name="RL_thigh_joint" axis="0 1 0" range="-1.6 3.5"/>
          <geom type="capsule" fromto="0 0 0 0 0 -0.213" size="0.022"/>
          <body name="RL_calf" pos="0 0 -0.213">
            <inertial pos="0 0 -0.1" mass="0.2" diaginertia="0.0012 0.0012 0.00005"/>
            <joint name="RL_calf_joint" axis="0 1 0" range="-2.7 -0.5"/>
            <geom type="capsule" fromto="0 0 0 0 0 -0.19" size="0.012"/>
            <geom name="RL_foot" class="foot" pos="0 0 -0.213" mass="0.05"/>
            <site name="RL_foot" pos="0 0 -0.213" size="0.03"/>
          </body>
        </body>
      </body>

      <body name="RR_hip" pos="-0.19 -0.05 0">
        <inertial pos="0 -0.03 0" mass="0.55" diaginertia="0.0005 0.0007 0.0005"/>
        <joint name="RR_hip_joint" axis="1 0 0" range="-0.9 0.9"/>
        <geom type="cylinder" size="0.045 0.02" quat="0.7071068 0.7071068 0 0"/>
        <body name="RR_thigh" pos="0 -0.0955 0">
          <inertial pos="0 0 -0.03" mass="1.0" diaginertia="0.005 0.005 0.001"/>
          <joint name="RR_thigh_joint" axis="0 1 0" range="-1.6 3.5"/>
          <geom type="capsule" fromto="0 0 0 0 0 -0.213" size="0.022"/>
          <body name="RR_calf" pos="0 0 -0.213">
            <inertial pos="0 0 -0.1" mass="0.2" diaginertia="0.0012 0.0012 0.00005"/>
            <joint name="RR_calf_joint" axis="0 1 0" range="-2.7 -0.5"/>
            <geom type="capsule" fromto="0 0 0 0 0 -0.19" size="0.012"/>
            <geom name="RR_foot" class="foot" pos="0 0 -0.213" mass="0.05"/>
            <site name="RR_foot" pos="0 0 -0.213" size="0.03"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <position name="FL_hip" joint="FL_hip_joint"/>
    <position name="FL_thigh" joint="FL_thigh_joint"/>
    <position name="FL_calf" joint="FL_calf_joint" class="calf_act"/>
    <position name="FR_hip" joint="FR_hip_joint"/>
    <position name="FR_thigh" joint="FR_thigh_joint"/>
    <position name="FR_calf" joint="FR_calf_joint" class="calf_act"/>
    <position name="RL_hip" joint="RL_hip_joint"/>
    <position name="RL_thigh" joint="RL_thigh_joint"/>
    <position name="RL_calf" joint="RL_calf_joint" class="calf_act"/>
    <position name="RR_hip" joint="RR_hip_joint"/>
    <position name="RR_thigh" joint="RR_thigh_joint"/>
    <position name="RR_calf" joint="RR_calf_joint" class="calf_act"/>
  </actuator>
</mujoco>

<!-- Kinematic humanoid for the pedestrian simulator (xionet_sim/sim/humanoid.py), 1.75 m tall.
     Written for this project. It is driven, never simulated: the walker sets qpos/qvel/qacc and
     mj_inverse evaluates the sensors, so masses only need to be positive. World x forward,
     y left, z up. Every hinge axis is signed so that a positive angle is anatomical flexion
     (leg/arm forward, knee/elbow bent) or abduction (limb away from the midline).
     The pelvis carries the root as 3 slides + yaw/pitch/roll hinges (intrinsic z-y-x), so the
     root's qvel/qacc are plain derivatives of the walker's scalar trajectories.
     Phone slots: one body "slot_<slot>" per attachment point; xionet_sim.sim.humanoid.add_phone
     puts the phone in each: 3 slides + 3 hinges (z-y-x) that hold the phone-to-site pose (offset
     + band-limited wobble), the phone's box and a site "phone_<slot>" read by accelerometer /
     gyro / frame sensors. Contacts are disabled: feet are not simulated. -->
<mujoco model="xionet_pedestrian">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.0025" gravity="0 0 -9.81">
    <flag contact="disable"/>
  </option>
  <visual>
    <global offwidth="640" offheight="480"/>
  </visual>
  <default>
    <geom type="capsule" density="1000" rgba="0.75 0.6 0.5 1"/>
    <joint damping="0" armature="0.01" limited="false"/>
  </default>
  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.3 0.35 0.4" rgb2="0.2 0.25 0.3" width="512" height="512"/>
    <material name="grid" texture="grid" texrepeat="8 8" reflectance="0.1"/>
  </asset>
  <worldbody>
    <light pos="0 0 5" dir="0 0 -1" directional="true"/>
    <geom name="floor" type="plane" size="50 50 0.1" material="grid"/>
    <body name="pelvis" pos="0 0 0">
      <camera name="track" mode="trackcom" pos="2.6 -2.6 1.4" xyaxes="0.707 0.707 0 -0.25 0.25 0.93"/>
      <joint name="root_x" type="slide" axis="1 0 0"/>
      <joint name="root_y" type="slide" axis="0 1 0"/>
      <joint name="root_z" type="slide" axis="0 0 1"/>
      <joint name="root_yaw" type="hinge" axis="0 0 1"/>
      <joint name="root_pitch" type="hinge" axis="0 1 0"/>
      <joint name="root_roll" type="hinge" axis="1 0 0"/>
      <geom name="pelvis" fromto="0 -0.09 0 0 0.09 0" size="0.1"/>
      <site name="pelvis_center" pos="0 0 0" size="0.01"/>
      <body name="slot_back_pocket" pos="-0.115 -0.08 -0.11"/>
      <body name="torso" pos="0 0 0.1">
        <joint name="spine_twist" type="hinge" axis="0 0 1"/>
        <joint name="spine_lean" type="hinge" axis="0 1 0"/>
        <geom name="torso" fromto="0 0 0.05 0 0 0.33" size="0.13"/>
        <geom name="head" type="sphere" pos="0 0 0.55" size="0.1"/>
        <site name="chest" pos="0.1 0 0.25" size="0.01"/>
        <body name="slot_torso_back" pos="-0.19 0 0.22">
          <geom name="backpack" type="box" size="0.06 0.15 0.18" pos="-0.04 0 0" density="100" rgba="0.2 0.3 0.6 1"/>
        </body>
        <body name="upper_arm_r" pos="0 -0.19 0.35">
          <joint name="shoulder_flex_r" type="hinge" axis="0 -1 0"/>
          <joint name="shoulder_abd_r" type="hinge" axis="-1 0 0"/>
          <geom fromto="0 0 0 0 0 -0.29" size="0.04"/>
          <body name="forearm_r" pos="0 0 -0.29">
            <joint name="elbow_r" type="hinge" axis="0 -1 0"/>
            <geom fromto="0 0 0 0 0 -0.25" size="0.035"/>
            <body name="hand_r" pos="0 0 -0.25">
              <geom type="sphere" pos="0 0 -0.05" size="0.04"/>
              <body name="slot_hand" pos="0 0 -0.08"/>
            </body>
          </body>
        </body>
        <body name="upper_arm_l" pos="0 0.19 0.35">
          <joint name="shoulder_flex_l" type="hinge" axis="0 -1 0"/>
          <joint name="shoulder_abd_l" type="hinge" axis="1 0 0"/>
          <geom fromto="0 0 0 0 0 -0.29" size="0.04"/>
          <body name="forearm_l" pos="0 0 -0.29">
            <joint name="elbow_l" type="hinge" axis="0 -1 0"/>
            <geom fromto="0 0 0 0 0 -0.25" size="0.035"/>
            <geom type="sphere" pos="0 0 -0.3" size="0.04"/>
          </body>
        </body>
      </body>
      <body name="thigh_r" pos="0 -0.09 -0.05">
        <joint name="hip_flex_r" type="hinge" axis="0 -1 0"/>
        <joint name="hip_abd_r" type="hinge" axis="-1 0 0"/>
        <geom fromto="0 0 0 0 0 -0.42" size="0.06"/>
        <body name="slot_front_pocket" pos="0.07 -0.02 -0.13"/>
        <body name="shin_r" pos="0 0 -0.42">
          <joint name="knee_r" type="hinge" axis="0 1 0"/>
          <geom fromto="0 0 0 0 0 -0.4" size="0.045"/>
          <body name="foot_r" pos="0 0 -0.4">
            <joint name="ankle_r" type="hinge" axis="0 -1 0"/>
            <geom fromto="-0.04 0 -0.04 0.16 0 -0.04" size="0.035"/>
          </body>
        </body>
      </body>
      <body name="thigh_l" pos="0 0.09 -0.05">
        <joint name="hip_flex_l" type="hinge" axis="0 -1 0"/>
        <joint name="hip_abd_l" type="hinge" axis="1 0 0"/>
        <geom fromto="0 0 0 0 0 -0.42" size="0.06"/>
        <body name="shin_l" pos="0 0 -0.42">
          <joint name="knee_l" type="hinge" axis="0 1 0"/>
          <geom fromto="0 0 0 0 0 -0.4" size="0.045"/>
          <body name="foot_l" pos="0 0 -0.4">
            <joint name="ankle_l" type="hinge" axis="0 -1 0"/>
            <geom fromto="-0.04 0 -0.04 0.16 0 -0.04" size="0.035"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <sensor>
    <framepos name="chest_pos" objtype="site" objname="chest"/>
    <framelinvel name="chest_vel" objtype="site" objname="chest"/>
  </sensor>
</mujoco>

<!-- An inclined plane through the origin; its tilt (about the world y axis, uphill towards +x)
     is set at load time. The robot is attached by
     xionet_sim.sim.robots.compose. -->
<mujoco>
  <visual><headlight ambient="0.4 0.4 0.4" diffuse="0.6 0.6 0.6"/></visual>
  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.35 0.4 0.45" rgb2="0.25 0.3 0.35" width="512" height="512"/>
    <material name="grid" texture="grid" texrepeat="1 1" texuniform="true"/>
  </asset>
  <worldbody>
    <light pos="0 0 4" dir="0 0 -1" directional="true"/>
    <geom name="floor" type="plane" size="0 0 0.05" material="grid" rgba="0.25 0.25 0.28 1" contype="0" conaffinity="1" priority="1" friction="0.9 0.02 0.01"/>
  </worldbody>
</mujoco>

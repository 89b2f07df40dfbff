<!--
  A 1 kg X-configuration quadrotor for sourceseek_jax.

  The body inertia is set explicitly (a 0.25 m-diagonal frame with four
  motors).  The one geom is visual only and contacts are disabled: trunks, the
  ground and the arena walls are checked analytically in JAX once per control
  step.  Every extra geom costs MJX time at every physics step (measured: the
  arms and propellers as geoms cut 512-world stepping from about 317k to 188k
  physics steps/s), so arms, rotors and trees are added only to the viewer
  file that `sourceseek_jax.scene.write_world_mjcf` writes.

  Each rotor is a site actuator that pushes along the body z axis; gear[5] is
  the yaw reaction moment per newton of thrust, alternating with spin sense.
-->
<mujoco model="quadrotor">
  <compiler angle="radian"/>
  <option timestep="0.02" integrator="Euler" gravity="0 0 -9.81">
    <flag contact="disable"/>
  </option>

  <default>
    <geom contype="0" conaffinity="0" density="0"/>
    <motor ctrllimited="true" ctrlrange="0 6"/>
  </default>

  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1=".25 .35 .25" rgb2=".3 .4 .3" width="300" height="300"/>
    <material name="ground" texture="grid" texrepeat="20 20"/>
    <material name="frame" rgba=".2 .2 .25 1"/>
    <material name="rotor" rgba=".8 .3 .1 .6"/>
  </asset>

  <worldbody>
    <light pos="0 0 30" dir="0 0 -1" directional="true"/>
    <geom name="ground" type="plane" size="50 50 0.1" material="ground"/>
    <body name="drone" pos="0 0 2">
      <freejoint name="root"/>
      <inertial pos="0 0 0" mass="1.0" diaginertia="0.0075 0.0075 0.013"/>
      <geom name="core" type="box" size="0.06 0.06 0.03" material="frame"/>
      <site name="rotor_fl" pos="0.125 0.125 0.02"/>
      <site name="rotor_fr" pos="0.125 -0.125 0.02"/>
      <site name="rotor_rl" pos="-0.125 0.125 0.02"/>
      <site name="rotor_rr" pos="-0.125 -0.125 0.02"/>
    </body>
  </worldbody>

  <actuator>
    <!-- front-left and rear-right spin one way, the other two the other way -->
    <motor name="thrust_fl" site="rotor_fl" gear="0 0 1 0 0 -0.016"/>
    <motor name="thrust_fr" site="rotor_fr" gear="0 0 1 0 0 0.016"/>
    <motor name="thrust_rl" site="rotor_rl" gear="0 0 1 0 0 0.016"/>
    <motor name="thrust_rr" site="rotor_rr" gear="0 0 1 0 0 -0.016"/>
  </actuator>
</mujoco>

<!--
  InvertedDoublePendulum: a cart on a rail carrying two hinged poles.

  Physics parameters follow the Gym v2 `inverted_double_pendulum.xml` model;
  the layout and comments are liayn's own.
  State: qpos = [cart x (m), pole angle (rad), pole2 angle relative to pole (rad)],
  qvel = their rates. One actuator: a force on the cart, 500 N per unit of ctrl.
  Nothing collides: every geom has contype 0, so the only constraint is the
  rail limit on the cart.
-->
<mujoco model="liayn_inverted_double_pendulum">
  <compiler inertiafromgeom="true"/>

  <!-- 10 ms RK4 steps; the env applies each action for 5 of them. The tiny x
       component of gravity is part of the original model and breaks the
       perfect symmetry of the upright pose. -->
  <option timestep="0.01" integrator="RK4" gravity="1e-5 0 -9.81"/>

  <default>
    <joint damping="0.05"/>
    <geom contype="0" friction="1 0.1 0.1" rgba="0.7 0.7 0 1"/>
  </default>

  <worldbody>
    <!-- Decorative floor and rail: no contacts, no effect on the dynamics. -->
    <geom name="floor" type="plane" pos="0 0 -3.0" size="40 40 40" rgba="0.8 0.9 0.8 1"/>
    <geom name="rail" type="capsule" pos="0 0 0" quat="0.707 0 0.707 0" size="0.02 1"
          rgba="0.3 0.3 0.7 1"/>

    <body name="cart" pos="0 0 0">
      <!-- Rail travel is +-1 m. -->
      <joint name="slider" type="slide" pos="0 0 0" axis="1 0 0"
             limited="true" range="-1 1" margin="0.01"/>
      <!-- A capsule lying along x (rotated 90 degrees about y). -->
      <geom name="cart" type="capsule" pos="0 0 0" quat="0.707 0 0.707 0" size="0.1 0.1"/>

      <body name="pole" pos="0 0 0">
        <joint name="hinge" type="hinge" pos="0 0 0" axis="0 1 0"/>
        <geom name="cpole" type="capsule" fromto="0 0 0 0 0 0.6" size="0.045 0.3"
              rgba="0 0.7 0.7 1"/>

        <body name="pole2" pos="0 0 0.6">
          <joint name="hinge2" type="hinge" pos="0 0 0" axis="0 1 0"/>
          <geom name="cpole2" type="capsule" fromto="0 0 0 0 0 0.6" size="0.045 0.3"
                rgba="0 0.7 0.7 1"/>
          <!-- The reward reads this site: its height must stay above 1 m. -->
          <site name="tip" pos="0 0 .6" size="0.01 0.01"/>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <motor name="slide" joint="slider" gear="500" ctrllimited="true" ctrlrange="-1 1"/>
  </actuator>
</mujoco>

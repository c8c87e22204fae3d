<!--
  Walker2d: a planar biped (torso plus two three-segment legs).

  Physics parameters follow the Gym v3 `walker2d.xml` model (as Gymnasium ships it
  for MuJoCo 3 and loads in Walker2d-v4, in body-local coordinates); layout and
  comments are liayn's own. Angles in degrees, lengths in metres.

  Generalised coordinates, in order:
    rootx, rootz (reference height 1.25 m), rooty,
    thigh_joint, leg_joint, foot_joint            (right leg),
    thigh_left_joint, leg_left_joint, foot_left_joint (left leg).
  Six motors, gear 100, ctrl in [-1, 1].

  The two legs are geometrically identical; they differ only in foot friction
  (0.9 right, 1.9 left), a quirk of the v3 model that is kept because it is
  part of the published dynamics.
-->
<mujoco model="liayn_walker2d">
  <compiler angle="degree" inertiafromgeom="true"/>

  <!-- 2 ms RK4 steps; 4 per env step (8 ms). -->
  <option timestep="0.002" integrator="RK4"/>

  <default>
    <joint armature="0.01" damping=".1" limited="true"/>
    <!-- Robot geoms collide with the floor only (conaffinity 0 among themselves). -->
    <geom contype="1" conaffinity="0" condim="3" density="1000" friction=".7 .1 .1"
          rgba="0.8 0.6 .4 1"/>
  </default>

  <worldbody>
    <geom name="floor" type="plane" pos="0 0 0" size="40 40 40"
          conaffinity="1" condim="3" rgba="0.8 0.9 0.8 1"/>

    <body name="torso" pos="0 0 1.25">
      <joint name="rootx" type="slide" axis="1 0 0" pos="0 0 -1.25"
             limited="false" armature="0" damping="0" stiffness="0"/>
      <joint name="rootz" type="slide" axis="0 0 1" pos="0 0 -1.25" ref="1.25"
             limited="false" armature="0" damping="0" stiffness="0"/>
      <joint name="rooty" type="hinge" axis="0 1 0" pos="0 0 0"
             limited="false" armature="0" damping="0" stiffness="0"/>
      <geom name="torso_geom" type="capsule" size="0.05 0.2" friction="0.9"/>

      <!-- Right leg. -->
      <body name="thigh" pos="0 0 -0.2">
        <joint name="thigh_joint" type="hinge" axis="0 -1 0" pos="0 0 0" range="-150 0"/>
        <geom name="thigh_geom" type="capsule" pos="0 0 -0.225" size="0.05 0.225" friction="0.9"/>
        <body name="leg" pos="0 0 -0.7">
          <joint name="leg_joint" type="hinge" axis="0 -1 0" pos="0 0 0.25" range="-150 0"/>
          <geom name="leg_geom" type="capsule" size="0.04 0.25" friction="0.9"/>
          <!-- Foot capsule from x = -0.2 to 0.2 (ankle at x = 0), 0.1 m up. -->
          <body name="foot" pos="0.2 0 -0.35">
            <joint name="foot_joint" type="hinge" axis="0 -1 0" pos="-0.2 0 0.1" range="-45 45"/>
            <geom name="foot_geom" type="capsule" pos="-0.1 0 0.1" axisangle="0 1 0 -90"
                  size="0.06 0.1" friction="0.9"/>
          </body>
        </body>
      </body>

      <!-- Left leg: same geometry, grippier foot. -->
      <body name="thigh_left" pos="0 0 -0.2">
        <joint name="thigh_left_joint" type="hinge" axis="0 -1 0" pos="0 0 0" range="-150 0"/>
        <geom name="thigh_left_geom" type="capsule" pos="0 0 -0.225" size="0.05 0.225"
              friction="0.9" rgba=".7 .3 .6 1"/>
        <body name="leg_left" pos="0 0 -0.7">
          <joint name="leg_left_joint" type="hinge" axis="0 -1 0" pos="0 0 0.25" range="-150 0"/>
          <geom name="leg_left_geom" type="capsule" size="0.04 0.25" friction="0.9"
                rgba=".7 .3 .6 1"/>
          <body name="foot_left" pos="0.2 0 -0.35">
            <joint name="foot_left_joint" type="hinge" axis="0 -1 0" pos="-0.2 0 0.1" range="-45 45"/>
            <geom name="foot_left_geom" type="capsule" pos="-0.1 0 0.1" axisangle="0 1 0 -90"
                  size="0.06 0.1" friction="1.9" rgba=".7 .3 .6 1"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <motor joint="thigh_joint" gear="100" ctrllimited="true" ctrlrange="-1.0 1.0"/>
    <motor joint="leg_joint" gear="100" ctrllimited="true" ctrlrange="-1.0 1.0"/>
    <motor joint="foot_joint" gear="100" ctrllimited="true" ctrlrange="-1.0 1.0"/>
    <motor joint="thigh_left_joint" gear="100" ctrllimited="true" ctrlrange="-1.0 1.0"/>
    <motor joint="leg_left_joint" gear="100" ctrllimited="true" ctrlrange="-1.0 1.0"/>
    <motor joint="foot_left_joint" gear="100" ctrllimited="true" ctrlrange="-1.0 1.0"/>
  </actuator>
</mujoco>

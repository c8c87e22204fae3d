<!--
  Hopper: a planar one-legged robot (torso, thigh, leg, foot).

  Physics parameters follow the Gym v3 `hopper.xml` model (as Gymnasium ships it
  for MuJoCo 3, in body-local coordinates); layout and comments are liayn's own.
  Angles in this file are in degrees. Lengths in metres.

  Generalised coordinates, in order:
    rootx (slide, x), rootz (slide, z, reference height 1.25 m), rooty (hinge, pitch),
    thigh_joint, leg_joint, foot_joint (hinges about -y).
  Three motors, gear 200, ctrl in [-1, 1].
-->
<mujoco model="liayn_hopper">
  <compiler angle="degree" inertiafromgeom="true"/>

  <!-- 2 ms RK4 steps; the env repeats each action for 4 of them (8 ms). -->
  <option timestep="0.002" integrator="RK4"/>

  <default>
    <!-- Leg joints: unit armature and damping, always range-limited. -->
    <joint armature="1" damping="1" limited="true"/>
    <!-- Frictional (condim 1) soft contacts with a 1 mm margin. -->
    <geom contype="1" conaffinity="1" condim="1" margin="0.001"
          solref=".02 1" solimp=".8 .8 .01" rgba="0.8 0.6 .4 1"/>
    <motor ctrllimited="true" ctrlrange="-.4 .4"/>
  </default>

  <worldbody>
    <geom name="floor" type="plane" pos="0 0 0" size="20 20 .125"
          conaffinity="1" condim="3" rgba="0.8 0.9 0.8 1"/>

    <body name="torso" pos="0 0 1.25">
      <!-- The planar root: three unactuated, undamped degrees of freedom about
           the world origin (the slides) and the torso centre (the hinge). -->
      <joint name="rootx" type="slide" axis="1 0 0" pos="0 0 -1.25"
             limited="false" armature="0" damping="0" stiffness="0"/>
      <joint name="rootz" type="slide" axis="0 0 1" pos="0 0 -1.25" ref="1.25"
             limited="false" armature="0" damping="0" stiffness="0"/>
      <joint name="rooty" type="hinge" axis="0 1 0" pos="0 0 0"
             limited="false" armature="0" damping="0" stiffness="0"/>
      <geom name="torso_geom" type="capsule" size="0.05 0.2" friction="0.9"/>

      <!-- Hip 0.2 m below the torso centre. -->
      <body name="thigh" pos="0 0 -0.2">
        <joint name="thigh_joint" type="hinge" axis="0 -1 0" pos="0 0 0" range="-150 0"/>
        <geom name="thigh_geom" type="capsule" pos="0 0 -0.225" size="0.05 0.225" friction="0.9"/>

        <!-- Leg centre 0.35 m above the ground at the reference pose; knee at its top. -->
        <body name="leg" pos="0 0 -0.7">
          <joint name="leg_joint" type="hinge" axis="0 -1 0" pos="0 0 0.25" range="-150 0"/>
          <geom name="leg_geom" type="capsule" size="0.04 0.25" friction="0.9"/>

          <!-- Foot: a horizontal capsule from x = -0.13 to 0.26, 0.1 m above the
               ground, with the ankle at x = 0. -->
          <body name="foot" pos="0.13 0 -0.35">
            <joint name="foot_joint" type="hinge" axis="0 -1 0" pos="-0.13 0 0.1" range="-45 45"/>
            <geom name="foot_geom" type="capsule" pos="-0.065 0 0.1" size="0.06 0.195"
                  axisangle="0 1 0 -90" friction="2.0"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <motor joint="thigh_joint" gear="200.0" ctrllimited="true" ctrlrange="-1.0 1.0"/>
    <motor joint="leg_joint" gear="200.0" ctrllimited="true" ctrlrange="-1.0 1.0"/>
    <motor joint="foot_joint" gear="200.0" ctrllimited="true" ctrlrange="-1.0 1.0"/>
  </actuator>
</mujoco>

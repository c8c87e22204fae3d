<!--
  Ant: a spherical torso with four two-segment legs, free to move in 3-D.

  Physics parameters follow the Gym v3 `ant.xml` model; layout and comments are
  liayn's own. Angles in degrees, lengths in metres.

  Generalised coordinates: the free root joint (qpos: x y z, quaternion w x y z;
  qvel: linear then angular velocity, 6), then per leg a hip (yaw about z) and
  an ankle (about a horizontal axis): hip_1, ankle_1, hip_2, ankle_2, hip_3,
  ankle_3, hip_4, ankle_4. nq = 15, nv = 14.
  Eight motors, gear 150, ctrl in [-1, 1], listed leg 4 first, then legs 1..3.

  At the reference pose (all joint angles 0) every ankle sits outside its range
  (30..70 or -70..-30 degrees), so the limits push the legs down from the first
  step on; the v3 tasks start from this pose plus noise.
-->
<mujoco model="liayn_ant">
  <compiler angle="degree" inertiafromgeom="true"/>

  <!-- 10 ms RK4 steps; 5 per env step (50 ms). -->
  <option timestep="0.01" integrator="RK4"/>

  <default>
    <joint armature="1" damping="1" limited="true"/>
    <!-- Light robot (density 5), 1 cm contact margin, robot geoms touch the floor only. -->
    <geom conaffinity="0" condim="3" density="5.0" friction="1 0.5 0.5" margin="0.01"
          rgba="0.8 0.6 0.4 1"/>
  </default>

  <worldbody>
    <geom name="floor" type="plane" pos="0 0 0" size="40 40 40"
          conaffinity="1" condim="3" rgba="0.8 0.9 0.8 1"/>

    <body name="torso" pos="0 0 0.75">
      <geom name="torso_geom" type="sphere" pos="0 0 0" size="0.25"/>
      <joint name="root" type="free" pos="0 0 0"
             limited="false" armature="0" damping="0" margin="0.01"/>

      <!-- Leg 1, towards +x +y. Each leg: a fixed strut from the torso centre,
           then the hip segment, then the ankle segment twice as long. -->
      <body name="front_left_leg" pos="0 0 0">
        <geom name="aux_1_geom" type="capsule" fromto="0.0 0.0 0.0 0.2 0.2 0.0" size="0.08"/>
        <body name="aux_1" pos="0.2 0.2 0">
          <joint name="hip_1" type="hinge" pos="0.0 0.0 0.0" axis="0 0 1" range="-30 30"/>
          <geom name="left_leg_geom" type="capsule" fromto="0.0 0.0 0.0 0.2 0.2 0.0" size="0.08"/>
          <body name="foot_1" pos="0.2 0.2 0">
            <joint name="ankle_1" type="hinge" pos="0.0 0.0 0.0" axis="-1 1 0" range="30 70"/>
            <geom name="left_ankle_geom" type="capsule" fromto="0.0 0.0 0.0 0.4 0.4 0.0" size="0.08"/>
          </body>
        </body>
      </body>

      <!-- Leg 2, towards -x +y. -->
      <body name="front_right_leg" pos="0 0 0">
        <geom name="aux_2_geom" type="capsule" fromto="0.0 0.0 0.0 -0.2 0.2 0.0" size="0.08"/>
        <body name="aux_2" pos="-0.2 0.2 0">
          <joint name="hip_2" type="hinge" pos="0.0 0.0 0.0" axis="0 0 1" range="-30 30"/>
          <geom name="right_leg_geom" type="capsule" fromto="0.0 0.0 0.0 -0.2 0.2 0.0" size="0.08"/>
          <body name="foot_2" pos="-0.2 0.2 0">
            <joint name="ankle_2" type="hinge" pos="0.0 0.0 0.0" axis="1 1 0" range="-70 -30"/>
            <geom name="right_ankle_geom" type="capsule" fromto="0.0 0.0 0.0 -0.4 0.4 0.0" size="0.08"/>
          </body>
        </body>
      </body>

      <!-- Leg 3, towards -x -y. -->
      <body name="back_leg" pos="0 0 0">
        <geom name="aux_3_geom" type="capsule" fromto="0.0 0.0 0.0 -0.2 -0.2 0.0" size="0.08"/>
        <body name="aux_3" pos="-0.2 -0.2 0">
          <joint name="hip_3" type="hinge" pos="0.0 0.0 0.0" axis="0 0 1" range="-30 30"/>
          <geom name="back_leg_geom" type="capsule" fromto="0.0 0.0 0.0 -0.2 -0.2 0.0" size="0.08"/>
          <body name="foot_3" pos="-0.2 -0.2 0">
            <joint name="ankle_3" type="hinge" pos="0.0 0.0 0.0" axis="-1 1 0" range="-70 -30"/>
            <geom name="third_ankle_geom" type="capsule" fromto="0.0 0.0 0.0 -0.4 -0.4 0.0" size="0.08"/>
          </body>
        </body>
      </body>

      <!-- Leg 4, towards +x -y. -->
      <body name="right_back_leg" pos="0 0 0">
        <geom name="aux_4_geom" type="capsule" fromto="0.0 0.0 0.0 0.2 -0.2 0.0" size="0.08"/>
        <body name="aux_4" pos="0.2 -0.2 0">
          <joint name="hip_4" type="hinge" pos="0.0 0.0 0.0" axis="0 0 1" range="-30 30"/>
          <geom name="rightback_leg_geom" type="capsule" fromto="0.0 0.0 0.0 0.2 -0.2 0.0" size="0.08"/>
          <body name="foot_4" pos="0.2 -0.2 0">
            <joint name="ankle_4" type="hinge" pos="0.0 0.0 0.0" axis="1 1 0" range="30 70"/>
            <geom name="fourth_ankle_geom" type="capsule" fromto="0.0 0.0 0.0 0.4 -0.4 0.0" size="0.08"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <!-- Action order (leg 4, 1, 2, 3) is part of the task definition. -->
  <actuator>
    <motor joint="hip_4" gear="150" ctrllimited="true" ctrlrange="-1.0 1.0"/>
    <motor joint="ankle_4" gear="150" ctrllimited="true" ctrlrange="-1.0 1.0"/>
    <motor joint="hip_1" gear="150" ctrllimited="true" ctrlrange="-1.0 1.0"/>
    <motor joint="ankle_1" gear="150" ctrllimited="true" ctrlrange="-1.0 1.0"/>
    <motor joint="hip_2" gear="150" ctrllimited="true" ctrlrange="-1.0 1.0"/>
    <motor joint="ankle_2" gear="150" ctrllimited="true" ctrlrange="-1.0 1.0"/>
    <motor joint="hip_3" gear="150" ctrllimited="true" ctrlrange="-1.0 1.0"/>
    <motor joint="ankle_3" gear="150" ctrllimited="true" ctrlrange="-1.0 1.0"/>
  </actuator>
</mujoco>

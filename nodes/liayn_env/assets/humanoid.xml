<!--
  Humanoid: a 3-D biped with torso, two-joint abdomen, three-joint hips, knees,
  two-joint shoulders and elbows.

  Physics parameters follow the Gym v3 `humanoid.xml` model; layout and comments
  are liayn's own. Angles in degrees, lengths in metres.

  Generalised coordinates: the free root joint (nq 7 / nv 6), then
    abdomen_z, abdomen_y, abdomen_x,
    right_hip_x, right_hip_z, right_hip_y, right_knee,
    left_hip_x, left_hip_z, left_hip_y, left_knee,
    right_shoulder1, right_shoulder2, right_elbow,
    left_shoulder1, left_shoulder2, left_elbow.          nq = 24, nv = 23.
  17 motors, ctrl in [-0.4, 0.4]; their order (abdomen y, z, x first) differs
  from the joint order and is part of the task definition.

  Contacts: condim 1 (frictionless normal only) for the robot, condim 3 for the
  floor, so robot-floor contacts use the larger, 3. Robot parts also collide with
  each other (contype = conaffinity = 1). Solver: PGS, 50 iterations.
-->
<mujoco model="liayn_humanoid">
  <compiler angle="degree" inertiafromgeom="true"/>

  <!-- 3 ms RK4 steps; 5 per env step (15 ms). -->
  <option timestep="0.003" integrator="RK4" solver="PGS" iterations="50"/>

  <default>
    <joint armature="1" damping="1" limited="true"/>
    <geom contype="1" conaffinity="1" condim="1" margin="0.001" rgba="0.8 0.6 .4 1"/>
    <motor ctrllimited="true" ctrlrange="-.4 .4"/>
  </default>

  <worldbody>
    <geom name="floor" type="plane" pos="0 0 0" size="20 20 0.125"
          condim="3" friction="1 .1 .1" rgba="0.8 0.9 0.8 1"/>

    <body name="torso" pos="0 0 1.4">
      <joint name="root" type="free" pos="0 0 0"
             limited="false" armature="0" damping="0" stiffness="0"/>
      <!-- Chest (a capsule along y), head, upper waist. -->
      <geom name="torso1" type="capsule" fromto="0 -.07 0 0 .07 0" size="0.07"/>
      <geom name="head" type="sphere" pos="0 0 .19" size=".09"/>
      <geom name="uwaist" type="capsule" fromto="-.01 -.06 -.12 -.01 .06 -.12" size="0.06"/>

      <!-- Abdomen: lower waist (yaw + pitch) then pelvis (roll), each tilted
           slightly (quaternion 1 0 -0.002 0, normalised by the compiler). -->
      <body name="lwaist" pos="-.01 0 -0.260" quat="1.000 0 -0.002 0">
        <geom name="lwaist" type="capsule" fromto="0 -.06 0 0 .06 0" size="0.06"/>
        <joint name="abdomen_z" type="hinge" pos="0 0 0.065" axis="0 0 1" range="-45 45"
               armature="0.02" damping="5" stiffness="20"/>
        <joint name="abdomen_y" type="hinge" pos="0 0 0.065" axis="0 1 0" range="-75 30"
               armature="0.02" damping="5" stiffness="10"/>

        <body name="pelvis" pos="0 0 -0.165" quat="1.000 0 -0.002 0">
          <joint name="abdomen_x" type="hinge" pos="0 0 0.1" axis="1 0 0" range="-35 35"
                 armature="0.02" damping="5" stiffness="10"/>
          <geom name="butt" type="capsule" fromto="-.02 -.07 0 -.02 .07 0" size="0.09"/>

          <!-- Right leg: hip roll, yaw, pitch; knee; a ball foot. -->
          <body name="right_thigh" pos="0 -0.1 -0.04">
            <joint name="right_hip_x" type="hinge" pos="0 0 0" axis="1 0 0" range="-25 5"
                   armature="0.01" damping="5" stiffness="10"/>
            <joint name="right_hip_z" type="hinge" pos="0 0 0" axis="0 0 1" range="-60 35"
                   armature="0.01" damping="5" stiffness="10"/>
            <joint name="right_hip_y" type="hinge" pos="0 0 0" axis="0 1 0" range="-110 20"
                   armature="0.008" damping="5" stiffness="20"/>
            <geom name="right_thigh1" type="capsule" fromto="0 0 0 0 0.01 -.34" size="0.06"/>
            <body name="right_shin" pos="0 0.01 -0.403">
              <joint name="right_knee" type="hinge" pos="0 0 .02" axis="0 -1 0" range="-160 -2"
                     armature="0.006"/>
              <geom name="right_shin1" type="capsule" fromto="0 0 0 0 0 -.3" size="0.049"/>
              <body name="right_foot" pos="0 0 -0.45">
                <geom name="right_foot" type="sphere" pos="0 0 0.1" size="0.075"/>
              </body>
            </body>
          </body>

          <!-- Left leg: the right leg mirrored in y, with hip roll and yaw axes
               negated so that equal angles give mirrored poses. Two asymmetries
               of the v3 model are kept: hip-pitch armature 0.01 (right 0.008) and
               a weak knee spring (stiffness 1; the right knee has none). -->
          <body name="left_thigh" pos="0 0.1 -0.04">
            <joint name="left_hip_x" type="hinge" pos="0 0 0" axis="-1 0 0" range="-25 5"
                   armature="0.01" damping="5" stiffness="10"/>
            <joint name="left_hip_z" type="hinge" pos="0 0 0" axis="0 0 -1" range="-60 35"
                   armature="0.01" damping="5" stiffness="10"/>
            <joint name="left_hip_y" type="hinge" pos="0 0 0" axis="0 1 0" range="-110 20"
                   armature="0.01" damping="5" stiffness="20"/>
            <geom name="left_thigh1" type="capsule" fromto="0 0 0 0 -0.01 -.34" size="0.06"/>
            <body name="left_shin" pos="0 -0.01 -0.403">
              <joint name="left_knee" type="hinge" pos="0 0 .02" axis="0 -1 0" range="-160 -2"
                     armature="0.006" stiffness="1"/>
              <geom name="left_shin1" type="capsule" fromto="0 0 0 0 0 -.3" size="0.049"/>
              <body name="left_foot" pos="0 0 -0.45">
                <geom name="left_foot" type="sphere" pos="0 0 0.1" size="0.075"/>
              </body>
            </body>
          </body>
        </body>
      </body>

      <!-- Right arm: two shoulder hinges about skew axes, an elbow, a ball hand. -->
      <body name="right_upper_arm" pos="0 -0.17 0.06">
        <joint name="right_shoulder1" type="hinge" pos="0 0 0" axis="2 1 1" range="-85 60"
               armature="0.0068" stiffness="1"/>
        <joint name="right_shoulder2" type="hinge" pos="0 0 0" axis="0 -1 1" range="-85 60"
               armature="0.0051" stiffness="1"/>
        <geom name="right_uarm1" type="capsule" fromto="0 0 0 .16 -.16 -.16" size="0.04 0.16"/>
        <body name="right_lower_arm" pos=".18 -.18 -.18">
          <joint name="right_elbow" type="hinge" pos="0 0 0" axis="0 -1 1" range="-90 50"
                 armature="0.0028" stiffness="0"/>
          <geom name="right_larm" type="capsule" fromto="0.01 0.01 0.01 .17 .17 .17" size="0.031"/>
          <geom name="right_hand" type="sphere" pos=".18 .18 .18" size="0.04"/>
        </body>
      </body>

      <!-- Left arm. -->
      <body name="left_upper_arm" pos="0 0.17 0.06">
        <joint name="left_shoulder1" type="hinge" pos="0 0 0" axis="2 -1 1" range="-60 85"
               armature="0.0068" stiffness="1"/>
        <joint name="left_shoulder2" type="hinge" pos="0 0 0" axis="0 1 1" range="-60 85"
               armature="0.0051" stiffness="1"/>
        <geom name="left_uarm1" type="capsule" fromto="0 0 0 .16 .16 -.16" size="0.04 0.16"/>
        <body name="left_lower_arm" pos=".18 .18 -.18">
          <joint name="left_elbow" type="hinge" pos="0 0 0" axis="0 -1 -1" range="-90 50"
                 armature="0.0028" stiffness="0"/>
          <geom name="left_larm" type="capsule" fromto="0.01 -0.01 0.01 .17 -.17 .17" size="0.031"/>
          <geom name="left_hand" type="sphere" pos=".18 -.18 .18" size="0.04"/>
        </body>
      </body>
    </body>
  </worldbody>

  <!-- Hip-pitch/knee couplings. With no stiffness, damping or limits these
       tendons exert no force; they are kept so the compiled model matches v3. -->
  <tendon>
    <fixed name="left_hipknee">
      <joint joint="left_hip_y" coef="-1"/>
      <joint joint="left_knee" coef="1"/>
    </fixed>
    <fixed name="right_hipknee">
      <joint joint="right_hip_y" coef="-1"/>
      <joint joint="right_knee" coef="1"/>
    </fixed>
  </tendon>

  <actuator>
    <motor name="abdomen_y" joint="abdomen_y" gear="100"/>
    <motor name="abdomen_z" joint="abdomen_z" gear="100"/>
    <motor name="abdomen_x" joint="abdomen_x" gear="100"/>
    <motor name="right_hip_x" joint="right_hip_x" gear="100"/>
    <motor name="right_hip_z" joint="right_hip_z" gear="100"/>
    <motor name="right_hip_y" joint="right_hip_y" gear="300"/>
    <motor name="right_knee" joint="right_knee" gear="200"/>
    <motor name="left_hip_x" joint="left_hip_x" gear="100"/>
    <motor name="left_hip_z" joint="left_hip_z" gear="100"/>
    <motor name="left_hip_y" joint="left_hip_y" gear="300"/>
    <motor name="left_knee" joint="left_knee" gear="200"/>
    <motor name="right_shoulder1" joint="right_shoulder1" gear="25"/>
    <motor name="right_shoulder2" joint="right_shoulder2" gear="25"/>
    <motor name="right_elbow" joint="right_elbow" gear="25"/>
    <motor name="left_shoulder1" joint="left_shoulder1" gear="25"/>
    <motor name="left_shoulder2" joint="left_shoulder2" gear="25"/>
    <motor name="left_elbow" joint="left_elbow" gear="25"/>
  </actuator>
</mujoco>

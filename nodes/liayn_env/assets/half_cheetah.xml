<!--
  HalfCheetah: a planar quadruped-like runner (torso with head, back and front
  legs of three segments each).

  Physics parameters follow the Gym v3 `half_cheetah.xml` model; layout and
  comments are liayn's own. Angles in RADIANS here (unlike the other models),
  lengths in metres.

  Mass: the v3 model asks the compiler to rescale all masses to a 14 kg total
  (`settotalmass`, deprecated in MuJoCo 3, which warns and writes a log file).
  The same 14 kg comes here from one uniform geom density, 1000 kg/m^3 times
  14 / 21.1837... (the robot's volume-based mass at water density); compiled
  masses and inertias agree with the rescaled ones to within 1e-15.

  Generalised coordinates, in order:
    rootx, rootz, rooty (planar root, at the torso centre),
    bthigh, bshin, bfoot, fthigh, fshin, ffoot (hinges about +y).
  Leg joints are stiff springs (stiffness 60..240) about their zero pose with
  soft limits. Six motors, gears 120/90/60/120/60/30, ctrl in [-1, 1].
-->
<mujoco model="liayn_half_cheetah">
  <compiler angle="radian" inertiafromgeom="true"/>

  <!-- 10 ms semi-implicit Euler steps (the MuJoCo default integrator); 5 per env step. -->
  <option timestep="0.01" gravity="0 0 -9.81"/>

  <default>
    <joint armature=".1" damping=".01" stiffness="8" limited="true"
           solreflimit=".02 1" solimplimit="0 .8 .03"/>
    <geom contype="1" conaffinity="0" condim="3" friction=".4 .1 .1" density="660.8849500774735"
          solref="0.02 1" solimp="0.0 0.8 0.01" rgba="0.8 0.6 .4 1"/>
    <motor ctrllimited="true" ctrlrange="-1 1"/>
  </default>

  <worldbody>
    <geom name="floor" type="plane" pos="0 0 0" size="40 40 40"
          conaffinity="1" condim="3" rgba="0.8 0.9 0.8 1"/>

    <body name="torso" pos="0 0 .7">
      <joint name="rootx" type="slide" axis="1 0 0" pos="0 0 0"
             limited="false" armature="0" damping="0" stiffness="0"/>
      <joint name="rootz" type="slide" axis="0 0 1" pos="0 0 0"
             limited="false" armature="0" damping="0" stiffness="0"/>
      <joint name="rooty" type="hinge" axis="0 1 0" pos="0 0 0"
             limited="false" armature="0" damping="0" stiffness="0"/>
      <!-- A 1 m spine along x and a head tilted forward-up. -->
      <geom name="torso" type="capsule" fromto="-.5 0 0 .5 0 0" size="0.046"/>
      <geom name="head" type="capsule" pos=".6 0 .1" axisangle="0 1 0 .87" size="0.046 .15"/>

      <!-- Back leg, hanging from the rear end of the spine. -->
      <body name="bthigh" pos="-.5 0 0">
        <joint name="bthigh" type="hinge" axis="0 1 0" pos="0 0 0"
               range="-.52 1.05" stiffness="240" damping="6"/>
        <geom name="bthigh" type="capsule" pos=".1 0 -.13" axisangle="0 1 0 -3.8" size="0.046 .145"/>
        <body name="bshin" pos=".16 0 -.25">
          <joint name="bshin" type="hinge" axis="0 1 0" pos="0 0 0"
                 range="-.785 .785" stiffness="180" damping="4.5"/>
          <geom name="bshin" type="capsule" pos="-.14 0 -.07" axisangle="0 1 0 -2.03" size="0.046 .15"
                rgba="0.9 0.6 0.6 1"/>
          <body name="bfoot" pos="-.28 0 -.14">
            <joint name="bfoot" type="hinge" axis="0 1 0" pos="0 0 0"
                   range="-.4 .785" stiffness="120" damping="3"/>
            <geom name="bfoot" type="capsule" pos=".03 0 -.097" axisangle="0 1 0 -.27" size="0.046 .094"
                  rgba="0.9 0.6 0.6 1"/>
          </body>
        </body>
      </body>

      <!-- Front leg, hanging from the front end of the spine. -->
      <body name="fthigh" pos=".5 0 0">
        <joint name="fthigh" type="hinge" axis="0 1 0" pos="0 0 0"
               range="-1 .7" stiffness="180" damping="4.5"/>
        <geom name="fthigh" type="capsule" pos="-.07 0 -.12" axisangle="0 1 0 .52" size="0.046 .133"/>
        <body name="fshin" pos="-.14 0 -.24">
          <joint name="fshin" type="hinge" axis="0 1 0" pos="0 0 0"
                 range="-1.2 .87" stiffness="120" damping="3"/>
          <geom name="fshin" type="capsule" pos=".065 0 -.09" axisangle="0 1 0 -.6" size="0.046 .106"
                rgba="0.9 0.6 0.6 1"/>
          <body name="ffoot" pos=".13 0 -.18">
            <joint name="ffoot" type="hinge" axis="0 1 0" pos="0 0 0"
                   range="-.5 .5" stiffness="60" damping="1.5"/>
            <geom name="ffoot" type="capsule" pos=".045 0 -.07" axisangle="0 1 0 -.6" size="0.046 .07"
                  rgba="0.9 0.6 0.6 1"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <motor name="bthigh" joint="bthigh" gear="120"/>
    <motor name="bshin" joint="bshin" gear="90"/>
    <motor name="bfoot" joint="bfoot" gear="60"/>
    <motor name="fthigh" joint="fthigh" gear="120"/>
    <motor name="fshin" joint="fshin" gear="60"/>
    <motor name="ffoot" joint="ffoot" gear="30"/>
  </actuator>
</mujoco>

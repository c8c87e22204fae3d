<!--
  SAM with every learner in its own node, for ROS 2 (Jazzy) users with liayn's executables
  on their PATH:

    ros2 launch launch_scripts/sam_split.launch.xml params:=params/sam_wgangp_idp.yaml env:=InvertedDoublePendulum

  The learner is the critic trainer (it also evaluates and publishes the diagnostics), the
  discriminator trainer and the policy trainer exchange weights with it
  (/weights/discriminator, /weights/critic, /weights/actor_target), and the policy nodes,
  which act with /weights/actor, wait for all three trainers. Two rollout workers; add
  workers by copying a group and raising `workers`. Without ROS 2:
  LIAYN_D_NODE=1 LIAYN_ACTOR_NODE=1 launch_scripts/graph.sh params/sam_wgangp_idp.yaml 2
-->
<launch>
  <arg name="params" default="params/sam_wgangp_idp.yaml"/>
  <arg name="env" default="InvertedDoublePendulum"/>
  <arg name="seed" default="0"/>
  <arg name="workers" default="2"/>
  <arg name="run_dir" default="runs/split"/>

  <executable cmd="liayn learner --run-dir $(var run_dir) --remote-discriminator --remote-actor --ros-args --params-file $(var params) -p workers:=$(var workers) -p seed:=$(var seed)"
              name="learner" output="screen"/>
  <executable cmd="liayn discriminator --run-dir $(var run_dir)/discriminator --ros-args --params-file $(var params) -p workers:=$(var workers) -p seed:=$(var seed)"
              name="discriminator" output="log"/>
  <executable cmd="liayn policy-trainer --run-dir $(var run_dir)/policy_trainer --ros-args --params-file $(var params) -p workers:=$(var workers) -p seed:=$(var seed)"
              name="policy_trainer" output="log"/>

  <group>
    <executable cmd="liayn sim --env $(var env) --seed 0 --ros-args -r __ns:=/w0 -p publish_clock:=true"
                name="sim_w0" output="log"/>
    <executable cmd="liayn policy --env $(var env) --rank 0 --seed $(var seed) --ros-args -r __ns:=/w0 -p trainers:=3"
                name="policy_w0" output="log"/>
  </group>
  <group>
    <executable cmd="liayn sim --env $(var env) --seed 1 --ros-args -r __ns:=/w1 -p publish_clock:=false"
                name="sim_w1" output="log"/>
    <executable cmd="liayn policy --env $(var env) --rank 1 --seed $(var seed) --ros-args -r __ns:=/w1 -p trainers:=3"
                name="policy_w1" output="log"/>
  </group>
</launch>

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

  Every node is required (on_exit="shutdown"), as in sam_graph.launch.xml: when any of them
  ends, ros2 launch sends SIGINT to every other node, SIGTERM after `sigterm_timeout` (3 s)
  and SIGKILL `sigkill_timeout` (1 s) later, and exits (with status 0: it names the node
  that ended in its log). At the end of the budget the three trainers end at the same
  iteration, so the first one to leave stops the others as they finish theirs (SIGINT: after
  the iteration in progress, with a checkpoint). respawn:=true respawns the simulator and
  policy nodes instead (1 s after they end); the trainers stay required.
-->
<launch>
  <arg name="params" default="params/sam_wgangp_idp.yaml"/>
  <arg name="env" default="InvertedDoublePendulum"/>
  <arg name="seed" default="0"/>
  <arg name="workers" default="2"/>
  <arg name="run_dir" default="runs/split"/>
  <arg name="respawn" default="false" description="respawn a simulator or policy node that ends, instead of shutting down"/>
  <!-- ros2 launch reads these two launch configurations for every process it stops. -->
  <arg name="sigterm_timeout" default="3"/>
  <arg name="sigkill_timeout" default="1"/>

  <executable cmd="liayn learner --run-dir $(var run_dir) --remote-discriminator --remote-actor --ros-args --params-file $(var params) -p workers:=$(var workers) -p seed:=$(var seed)"
              name="learner" output="screen" on_exit="shutdown"/>
  <executable cmd="liayn discriminator --run-dir $(var run_dir)/discriminator --ros-args --params-file $(var params) -p workers:=$(var workers) -p seed:=$(var seed)"
              name="discriminator" output="log" on_exit="shutdown"/>
  <executable cmd="liayn policy-trainer --run-dir $(var run_dir)/policy_trainer --ros-args --params-file $(var params) -p workers:=$(var workers) -p seed:=$(var seed)"
              name="policy_trainer" output="log" on_exit="shutdown"/>

  <!-- Each worker node twice: required by default, respawned with respawn:=true (ros2 launch
       runs on_exit on every exit, a respawned one too, so one node cannot be both). -->
  <group>
    <executable cmd="liayn sim --env $(var env) --seed 0 --ros-args -r __ns:=/w0 -p publish_clock:=true"
                name="sim_w0" output="log" on_exit="shutdown" unless="$(var respawn)"/>
    <executable cmd="liayn sim --env $(var env) --seed 0 --ros-args -r __ns:=/w0 -p publish_clock:=true"
                name="sim_w0" output="log" respawn="true" respawn_delay="1.0" if="$(var respawn)"/>
    <executable cmd="liayn policy --env $(var env) --rank 0 --seed $(var seed) --ros-args -r __ns:=/w0 -p trainers:=3"
                name="policy_w0" output="log" on_exit="shutdown" unless="$(var respawn)"/>
    <executable cmd="liayn policy --env $(var env) --rank 0 --seed $(var seed) --ros-args -r __ns:=/w0 -p trainers:=3"
                name="policy_w0" output="log" respawn="true" respawn_delay="1.0" if="$(var respawn)"/>
  </group>
  <group>
    <executable cmd="liayn sim --env $(var env) --seed 1 --ros-args -r __ns:=/w1 -p publish_clock:=false"
                name="sim_w1" output="log" on_exit="shutdown" unless="$(var respawn)"/>
    <executable cmd="liayn sim --env $(var env) --seed 1 --ros-args -r __ns:=/w1 -p publish_clock:=false"
                name="sim_w1" output="log" respawn="true" respawn_delay="1.0" if="$(var respawn)"/>
    <executable cmd="liayn policy --env $(var env) --rank 1 --seed $(var seed) --ros-args -r __ns:=/w1 -p trainers:=3"
                name="policy_w1" output="log" on_exit="shutdown" unless="$(var respawn)"/>
    <executable cmd="liayn policy --env $(var env) --rank 1 --seed $(var seed) --ros-args -r __ns:=/w1 -p trainers:=3"
                name="policy_w1" output="log" respawn="true" respawn_delay="1.0" if="$(var respawn)"/>
  </group>
</launch>

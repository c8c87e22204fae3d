<!--
  SAM as a ROS 2 graph for users who have ROS 2 (Jazzy) and liayn's executables on their
  PATH (installed with cargo install from nodes/liayn; the nodes are `liayn NODE`):

    ros2 launch launch_scripts/sam_graph.launch.xml params:=params/sam_wgangp_idp.yaml env:=InvertedDoublePendulum

  Two rollout workers (/w0, /w1), each a simulator node and a policy node, and the
  learner. Add workers by copying a group and raising `workers`. The same graph without
  ROS 2 installed: launch_scripts/graph.sh params/sam_wgangp_idp.yaml 2

  Every node is required (on_exit="shutdown"): when any of them ends, for whatever reason
  (the learner at the end of its budget, an error, kill -9), ros2 launch shuts the whole
  launch down: SIGINT to every other node, SIGTERM after `sigterm_timeout` seconds and
  SIGKILL `sigkill_timeout` seconds later (here 3 and 1, so every node is gone within 4 s;
  ros2 launch's defaults are 5 and 5). ros2 launch itself still exits 0 then: it reports
  the node that ended in its log ("process has died [pid N, exit code -9, ...]"), and its
  exit status is non-zero only for errors of its own; graph.sh exits with the node's status.
  respawn:=true makes the simulator and policy nodes respawn instead (1 s after they end,
  as LIAYN_RESPAWN=1 does for graph.sh); the learner stays required.
-->
<launch>
  <arg name="params" default="params/sam_wgangp_idp.yaml"/>
  <arg name="env" default="InvertedDoublePendulum"/>
  <arg name="seed" default="0"/>
  <arg name="workers" default="2"/>
  <arg name="respawn" default="false" description="respawn a simulator or policy node that ends, instead of shutting down"/>
  <!-- ros2 launch reads these two launch configurations for every process it stops. -->
  <arg name="sigterm_timeout" default="3"/>
  <arg name="sigkill_timeout" default="1"/>

  <executable cmd="liayn learner --ros-args --params-file $(var params) -p workers:=$(var workers) -p seed:=$(var seed)"
              name="learner" output="screen" on_exit="shutdown"/>

  <!-- Each worker node twice: required by default, respawned with respawn:=true (ros2 launch
       runs on_exit on every exit, a respawned one too, so one node cannot be both). -->
  <group>
    <executable cmd="liayn sim --env $(var env) --seed 0 --ros-args -r __ns:=/w0 -p publish_clock:=true"
                name="sim_w0" output="log" on_exit="shutdown" unless="$(var respawn)"/>
    <executable cmd="liayn sim --env $(var env) --seed 0 --ros-args -r __ns:=/w0 -p publish_clock:=true"
                name="sim_w0" output="log" respawn="true" respawn_delay="1.0" if="$(var respawn)"/>
    <executable cmd="liayn policy --env $(var env) --rank 0 --seed $(var seed) --ros-args -r __ns:=/w0"
                name="policy_w0" output="log" on_exit="shutdown" unless="$(var respawn)"/>
    <executable cmd="liayn policy --env $(var env) --rank 0 --seed $(var seed) --ros-args -r __ns:=/w0"
                name="policy_w0" output="log" respawn="true" respawn_delay="1.0" if="$(var respawn)"/>
  </group>
  <group>
    <executable cmd="liayn sim --env $(var env) --seed 1 --ros-args -r __ns:=/w1 -p publish_clock:=false"
                name="sim_w1" output="log" on_exit="shutdown" unless="$(var respawn)"/>
    <executable cmd="liayn sim --env $(var env) --seed 1 --ros-args -r __ns:=/w1 -p publish_clock:=false"
                name="sim_w1" output="log" respawn="true" respawn_delay="1.0" if="$(var respawn)"/>
    <executable cmd="liayn policy --env $(var env) --rank 1 --seed $(var seed) --ros-args -r __ns:=/w1"
                name="policy_w1" output="log" on_exit="shutdown" unless="$(var respawn)"/>
    <executable cmd="liayn policy --env $(var env) --rank 1 --seed $(var seed) --ros-args -r __ns:=/w1"
                name="policy_w1" output="log" respawn="true" respawn_delay="1.0" if="$(var respawn)"/>
  </group>
</launch>

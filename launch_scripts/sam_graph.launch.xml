<!--
  SAM as a ROS 2 graph for users who have ROS 2 (Jazzy) and liayn's executables on their
  PATH (installed with cargo install from nodes/liayn; the nodes are `liayn NODE`):

    ros2 launch launch_scripts/sam_graph.launch.xml params:=params/sam_wgangp_idp.yaml env:=InvertedDoublePendulum

  Two rollout workers (/w0, /w1), each a simulator node and a policy node, and the
  learner. Add workers by copying a group and raising `workers`. The same graph without
  ROS 2 installed: launch_scripts/graph.sh params/sam_wgangp_idp.yaml 2
-->
<launch>
  <arg name="params" default="params/sam_wgangp_idp.yaml"/>
  <arg name="env" default="InvertedDoublePendulum"/>
  <arg name="seed" default="0"/>
  <arg name="workers" default="2"/>

  <executable cmd="liayn learner --ros-args --params-file $(var params) -p workers:=$(var workers) -p seed:=$(var seed)"
              name="learner" output="screen"/>

  <group>
    <executable cmd="liayn sim --env $(var env) --seed 0 --ros-args -r __ns:=/w0 -p publish_clock:=true"
                name="sim_w0" output="log"/>
    <executable cmd="liayn policy --env $(var env) --rank 0 --seed $(var seed) --ros-args -r __ns:=/w0"
                name="policy_w0" output="log"/>
  </group>
  <group>
    <executable cmd="liayn sim --env $(var env) --seed 1 --ros-args -r __ns:=/w1 -p publish_clock:=false"
                name="sim_w1" output="log"/>
    <executable cmd="liayn policy --env $(var env) --rank 1 --seed $(var seed) --ros-args -r __ns:=/w1"
                name="policy_w1" output="log"/>
  </group>
</launch>

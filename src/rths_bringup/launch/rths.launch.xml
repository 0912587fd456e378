<?xml version="1.0"?>
<!--
  The RTHS graph on a full ROS 2 install: the four nodes of `rths run`, as separate processes.

    rths params CONFIG   (writes the parameter files; its output option names RUN_DIR)
    ros2 launch rths_bringup rths.launch.xml params_dir:=RUN_DIR/params
      [simulated_actuator:=false   with actuator_node: external, as rths params prints]

  The numerical substructure waits for the recorder and the rest of the graph before step 0
  and ends the run; stop the launch (Ctrl-C) once it reports "finished", then
  `rths evaluate RUN_DIR/recording`.
-->
<launch>
  <arg name="params_dir"
       description="folder with recorder.yaml, actuator.yaml, compensator.yaml and numerical_substructure.yaml (rths params writes it)"/>
  <arg name="simulated_actuator" default="true"
       description="false for actuator_node: external (the lab's driver takes the actuator's place; rths params says so)"/>
  <group>
    <push_ros_namespace namespace="rths"/>
    <node pkg="rths_bringup" exec="recorder" name="recorder" output="screen">
      <param from="$(var params_dir)/recorder.yaml"/>
    </node>
    <node pkg="rths_actuator_sim" exec="actuator" name="actuator" output="screen"
          if="$(var simulated_actuator)">
      <param from="$(var params_dir)/actuator.yaml"/>
    </node>
    <node pkg="rths_compensator" exec="compensator" name="compensator" output="screen">
      <param from="$(var params_dir)/compensator.yaml"/>
    </node>
    <node pkg="rths_numerical" exec="numerical_substructure" name="numerical_substructure"
          output="screen">
      <param from="$(var params_dir)/numerical_substructure.yaml"/>
    </node>
  </group>
</launch>

<launch>
  <!-- The paper's loop over ROS: simulated operator (device) -> haptic generator -> UAV. -->
  <arg name="scenario" default="paper_wall"/>
  <arg name="method" default="l2"/>
  <arg name="k" default="1.0"/>
  <arg name="E_max" default="0.05"/>
  <arg name="energy_rate" default="paper"/>
  <arg name="device" default="generic"/>
  <arg name="uav" default="generic"/>
  <arg name="authority" default="operator"/>
  <node pkg="safeteleop" type="safeteleop_node" name="safeteleop_uav" output="screen"
        args="uav --scenario $(arg scenario) --uav $(arg uav)" required="true"/>
  <node pkg="safeteleop" type="safeteleop_node" name="safeteleop_generator" output="screen"
        args="generator --scenario $(arg scenario) --method $(arg method) --k $(arg k)
              --E-max $(arg E_max) --energy-rate $(arg energy_rate) --device $(arg device)
              --uav $(arg uav) --authority $(arg authority)"
        required="true"/>
  <node pkg="safeteleop" type="safeteleop_node" name="safeteleop_operator" output="screen"
        args="operator --scenario $(arg scenario) --device $(arg device)"/>
</launch>

<launch>
  <!-- The paper's loop over ROS: simulated operator (device) -> haptic generator -> UAV. -->
  <arg name="scenario" default="paper_wall"/>
  <!-- The generator's force-law flags, as on the command line (empty: the law's defaults). -->
  <arg name="law" default=""/>
  <arg name="device" default="generic"/>
  <arg name="uav" default="generic"/>
  <node pkg="safeteleop" type="safeteleop_node" name="safeteleop_uav" output="screen"
        args="uav --scenario $(arg scenario) --uav $(arg uav)" required="true"/>
  <node pkg="safeteleop" type="safeteleop_node" name="safeteleop_generator" output="screen"
        args="generator --scenario $(arg scenario) $(arg law) --device $(arg device)
              --uav $(arg uav)"
        required="true"/>
  <node pkg="safeteleop" type="safeteleop_node" name="safeteleop_operator" output="screen"
        args="operator --scenario $(arg scenario) --device $(arg device)"/>
</launch>

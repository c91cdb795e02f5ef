<?xml version="1.0"?>
<package format="2">
  <name>std_msgs</name>
  <version>0.0.0</version>
  <description>The few std_msgs message definitions vigil-ros uses, copied unchanged from ROS 1 (Debian bookworm).</description>
  <maintainer email="none@example.invalid">vigil</maintainer>
  <license>BSD</license>
  <buildtool_depend>catkin</buildtool_depend>
</package>

<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>precision_stage_ros</name>
  <version>0.1.0</version>
  <description>
    Lock-step ROS 2 simulation and Slotine-Li adaptive control of a high-precision motion
    stage, with rosbag2-compatible MCAP logging and analysis.
  </description>
  <maintainer email="maintainers@precision-stage.dev">precision_stage_ros maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <!-- The launch file (launch/benchmark.launch.py). -->
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <!-- MCAP logs: mcap and mcap_ros2 come from pip (setup.py's mcap extra); the chunk codecs. -->
  <exec_depend>python3-zstandard</exec_depend>
  <exec_depend>python3-lz4</exec_depend>
  <!-- frf and verify (python-control is pip-only: setup.py's frf extra). -->
  <exec_depend>python3-scipy</exec_depend>
  <!-- analyze/frf/sweep plots. -->
  <exec_depend>python3-matplotlib</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-pytest-timeout</test_depend>
  <test_depend>python3-hypothesis</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>

<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>gyro_sim</name>
  <version>0.1.0</version>
  <description>
    Simulates gyroscopes on a base fixed to the rotating Earth (a non-contact
    gyroscope in a two-axis gimbal, and a long-period gyrocompass), checks
    their motion against first-order and exact theory, and records runs to
    rosbag2-layout MCAP bags.
  </description>
  <maintainer email="dev@gyro-sim.invalid">gyro_sim developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-zstandard</exec_depend>
  <!-- rosbags comes from pip (setup.py install_requires; this is its rosdep pip key): it reads other
       drivers' rosbag2 bags, MCAP and sqlite3 (gyro_sim.rigdata). pyarrow, for gyro_sweep's Parquet and
       rig CSV logs, also comes from pip through setup.py. -->
  <exec_depend>python3-rosbags-pip</exec_depend>
  <!-- allantools comes from pip too (setup.py install_requires; its rosdep pip key): the Allan deviation of
       a fit's residuals and its confidence (gyro_monitor.residual_noise, docs/noise.md). -->
  <exec_depend>python3-allantools-pip</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>

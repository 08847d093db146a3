<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>train_rough_ros</name>
  <version>0.1.0</version>
  <description>
    On-board rail-roughness monitoring: a Dual Kalman Filter on a substructure-reduced
    vehicle model turns axle-box accelerations and odometry into rail roughness versus
    chainage and isolated-defect alerts.
  </description>
  <maintainer email="dev@train-rough-ros.invalid">train_rough_ros developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-h5py</exec_depend>        <!-- train-rough import: HDF5, .mat v7.3 -->
  <exec_depend>python3-pyarrow</exec_depend>     <!-- train-rough import: CSV, Parquet -->

  <test_depend>ament_flake8</test_depend>
  <test_depend>ament_pep257</test_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>

<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>coil_deploy</name>
  <version>0.1.0</version>
  <description>Simulation and force control of robotic endovascular coil deployment (van der Staaij, TU Delft 2022) as a ROS 2 node graph.</description>
  <maintainer email="maintainers@coil-deploy.invalid">coil_deploy maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>lifecycle_msgs</exec_depend>
  <!-- launch/bringup.launch.py -->
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-shapely</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- trimesh has no apt package on Ubuntu 24.04: its rosdep key is the pip one. -->
  <exec_depend>python3-trimesh-pip</exec_depend>
  <!-- The robustness studies (python -m coil_deploy.study: dask, distributed, pandas,
       pyarrow, SALib, pinned in requirements.txt) are no dependency of the node graph:
       they run from the project's .venv or on a Dask cluster, not from this package.
       Likewise mcap (pinned), used only by the bag repair tool, python -m coil_deploy.bag
       repair. -->
  <!-- rosbags (bag I/O, pinned in requirements.txt) has no rosdep key at all (neither
       apt nor pip in rosdistro's rosdep/python.yaml): install it with
       `pip install rosbags==<pin>` (docker/Dockerfile does); a key here would make
       `rosdep install` fail with "Cannot locate rosdep definition". -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>

<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>cbf_filter</name>
  <version>0.1.0</version>
  <description>
    Sampled control-barrier-function safety filter for joint-velocity
    commands of a robot arm: it keeps the arm collision-free with respect to
    obstacles and itself while staying as close as possible to the nominal
    command.
  </description>
  <maintainer email="cbf-filter@example.com">cbf_filter maintainers</maintainer>
  <license>Apache-2.0</license>

  <!-- ROS 2 Jazzy runtime: client library and message packages. -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <!-- launch/filter.launch.py (`ros2 launch cbf_filter filter.launch.py`). -->
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>ros2launch</exec_depend>

  <!-- Python libraries, by rosdep key. pinocchio and coal are ROS packages
       (ros-jazzy-pinocchio, ros-jazzy-coal). Libraries that have no system
       rosdep key use the pip-style key python3-<name>-pip, which rosdep
       resolves with pip. Four of those are not in the official rosdistro:
       rosdep/cbf_filter.yaml defines them (README, "In your ROS 2 Jazzy
       workspace", registers it); rosdep/official_keys.txt lists the others,
       with the date they were checked. The exact versions we test with are pinned in
       requirements.txt. -->
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <exec_depend>pinocchio</exec_depend>
  <exec_depend>coal</exec_depend>
  <exec_depend>python3-clarabel-pip</exec_depend>
  <exec_depend>python3-osqp-pip</exec_depend>
  <exec_depend>python3-yourdfpy-pip</exec_depend>
  <exec_depend>python3-mcap-pip</exec_depend>
  <exec_depend>python3-mcap-ros2-support-pip</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>

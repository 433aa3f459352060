<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>pantograph_control</name>
  <version>0.1.0</version>
  <description>
    Robust trajectory-tracking control of a 3D translational pantograph manipulator:
    kinematics, lumped-mass nominal plant, IPID / NRIC / FFOPID controllers, a PyBullet
    closed-chain plant, and ROS 2 nodes (plant, controller, trajectory).
  </description>
  <!-- catkin_pkg silently ignores a package.xml it finds invalid: keep the e-mail well formed
       (test/test_packaging.py checks that the file parses and validates with no warning). -->
  <maintainer email="pantograph-control@example.com">pantograph_control maintainers</maintainer>
  <license>Apache-2.0</license>

  <!-- Runtime: ROS 2 client library and the message packages the nodes use. -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <!-- launch/*.py (ros2 launch, apt ROS only; without it use the pantograph_launch script). -->
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <!-- The follow_joint_trajectory action (apt ROS; optional: without it the node logs that it is not served,
       and the pip install, which has no control_msgs, runs without it). -->
  <exec_depend>control_msgs</exec_depend>

  <!-- Runtime: plain Python (rosdep keys). PyBullet has no distribution package: its rosdep
       key is the pip one, python3-pybullet-pip (rosdistro rosdep/python.yaml). -->
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <exec_depend>python3-pybullet-pip</exec_depend>
  <!-- Not listed (no rosdep key checked): rosbags, mcap, mcap-ros2-support, used only by
       pantograph_record/pantograph_report on machines without rosbag2. With apt ROS use
       `ros2 bag`, or `pip install -r requirements/dev.txt`. Nor foxglove-sdk (pantograph_view, opt-in,
       the nodes never import it) and websockets (its test's client): pip only, in requirements/dev.txt. -->

  <!-- Tests (colcon test / pytest). -->
  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-pytest-timeout</test_depend>
  <test_depend>ament_copyright</test_depend>
  <test_depend>ament_flake8</test_depend>
  <test_depend>ament_pep257</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>

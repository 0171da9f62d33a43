<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>mpc_wall</name>
  <version>0.1.0</version>
  <description>
    LiDAR wall following with model-predictive control (and the RSS lab 3 PD as fallback) for
    1/10-scale Ackermann cars (MIT RSS racecar, F1TENTH) on ROS 2 Jazzy: wall_follower,
    safety_controller, drive_mux and sim_bridge. Install on Ubuntu 24.04: README.md, "ROS 2 nodes"
    (a venv with system site packages for casadi and osqp, built with python -m colcon).
  </description>
  <maintainer email="mpc_wall@example.com">mpc_wall maintainers</maintainer>
  <license>MIT</license>

  <!-- ROS packages the nodes (nodes/*.py) and launch files (launch/*.py) import;
       tests/test_ros_packaging.py checks this list against their imports -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>ackermann_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>tf2_msgs</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>

  <!-- Python libraries (rosdep keys of rosdistro's rosdep/python.yaml): apt packages on Ubuntu 24.04 -->
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>  <!-- occupancy maps and world files (sim_bridge) -->
  <exec_depend>python3-pil</exec_depend>   <!-- map images (sim_bridge) -->
  <!-- casadi: the rosdep key casadi-pip installs it with pip; on Ubuntu 24.04 that needs PIP_BREAK_SYSTEM_PACKAGES=1
       (rosdep's "Pip installation after PEP 668"); in the README's venv recipe give rosdep skip-keys casadi-pip -->
  <exec_depend>casadi-pip</exec_depend>
  <!-- piqp (>= 0.6, the MPC's default QP solver) and osqp (>= 1.0, the other one, MPCConfig.solver): no rosdep
       keys; pip install "piqp>=0.6" "osqp>=1.0" into the venv (README).
       numba (optional: the simulator's LiDAR casting in sim_bridge; numpy fallback without it): no rosdep key for
       Ubuntu 24.04 (python3-numba resolves for debian, bionic and focal only); pip install numba into the venv. -->

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>

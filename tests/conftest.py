"""Fixtures of the ROS 2 tests (tests/test_ros_*.py); defined in tests/ros_helpers.py.

Importing ros_helpers gives the test session its own ROS_DOMAIN_ID and localhost-only
discovery before anything initialises rclpy.
"""

from tests.ros_helpers import probe, rclpy_session, ros_install, start_node  # noqa: F401

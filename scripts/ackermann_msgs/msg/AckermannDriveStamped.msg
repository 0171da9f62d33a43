# Time-stamped drive command for a vehicle with Ackermann steering.
# Interface-compatible with ros-drivers/ackermann_msgs (BSD licence).
std_msgs/Header header
AckermannDrive drive

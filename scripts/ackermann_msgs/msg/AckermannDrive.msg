# Drive command for a car-like vehicle with Ackermann (front-wheel) steering.
# Interface-compatible with ros-drivers/ackermann_msgs (BSD licence).
#
# The steering angle is that of a single virtual front wheel at the centre
# of the front axle (bicycle model); positive is to the left. It is not the
# angle of a steering wheel.
float32 steering_angle          # desired virtual wheel angle (rad)
float32 steering_angle_velocity # desired rate of change of the angle (rad/s)

# Speed, acceleration and jerk are measured at the vehicle's centre of
# rotation (usually the middle of the rear axle). Speed is signed: negative
# means reverse. For acceleration and jerk, zero means "change as fast as
# possible" and a positive value is a limit on the absolute magnitude.
float32 speed                   # desired forward speed (m/s)
float32 acceleration            # desired acceleration (m/s^2)
float32 jerk                    # desired jerk (m/s^3)

# Parameters of the four mpc_wall nodes (ros__parameters form), equal to the built-in defaults.
# Dotted library settings are nested maps (pd: {kp: ...} is the parameter pd.kp); units in the comments.
# Used by launch/car.launch.py and launch/sim.launch.py. tests/test_ros_launch.py checks every name and
# default against the nodes; after changing a default regenerate with
#   .venv/bin/python -m tests.ros_helpers --write-params
# sim_bridge also takes start_x / start_y / start_yaw [m, m, rad] (default NaN = the scenario's start).

wall_follower:
  ros__parameters:
    scan_topic: "/scan"  # LaserScan input topic (read-only)
    drive_topic: "/drive"  # AckermannDriveStamped output topic (read-only)
    drive_frame_id: "base_link"  # frame_id of the drive commands (read-only)
    vehicle_preset: "mit_racecar"  # vehicle geometry and limits: mit_racecar or f1tenth (read-only)
    scan_timeout: 0.15  # no scan for this long -> zero speed [s] (6 scans at 40 Hz; 0.6 m at 4 m/s)
    odom_topic: "/odom"  # nav_msgs/Odometry input: the measured speed (MIT car: /vesc/odom) (read-only)
    applied_topic: "/vesc/low_level/ackermann_cmd"  # the command the drive was given (the mux's output): without odometry the speed estimate follows i...
    odom_timeout: 0.2  # odometry older than this is not used: the follower gets no speed [s]
    marker_length: 3.0  # length of the drawn wall lines [m]
    side: -1  # followed side, +1 left / -1 right.
    velocity: 1.0  # commanded speed [m/s], 0 <= velocity <= vehicle.max_speed.
    desired_distance: 1.0  # LiDAR-to-wall distance to hold [m] (> 0).
    controller: "mpc"  # "mpc" (default: the corridor MPC, mpc_wall.corridor_mpc), "pd" (the seed) or "pp" (pure pursuit o...
    pd:
      kp: 2.0  # proportional gain [rad/m] (2.0 in the report).
      kd: 1.0  # derivative gain [rad s/m] (1.0 in the report).
    front_turn:
      enabled: true  # use the heuristic.
      half_angle: 0.04363323129985824  # half-width of the forward cone [rad] (2.5 deg in the report).
      c_v: 0.7  # speed coefficient [s]. The report does not give it; 0.7 s makes the trigger distance at 1 m/s and...
      c_d: 1.5  # desired-distance coefficient [-] (1.5 in the report).
    seek:
      curvature: 0.6  # path curvature towards the followed side [1/m] (bounded by the steering limit).
      speed_factor: 0.5  # fraction of the configured velocity while seeking [-].
    perception:
      method: "robust"  # "robust" (RANSAC + weighted LS, default) or "lstsq" (the seed's fit).
      sector_min: 0.17453292519943295  # start of the side sector, from the heading towards the side [rad].
      sector_max: 2.356194490192345  # end of the side sector [rad] (> pi/2 looks behind the LiDAR).
      range_cut_factor: 2.0  # side points farther than factor x desired distance are dropped.
      min_fit_range: 1.0  # ... but the cut is never below this range [m].
      min_points: 5  # fewest inliers for a valid wall.
      inlier_threshold: 0.05  # RANSAC inlier band, perpendicular [m].
      max_residual: 0.1  # weighted RMS residual above which the wall is not trusted [m].
      max_wall_angle: 1.0471975511965976  # a side fit steeper than this relative to the heading is not a wall to follow (it is the far wall ...
      front_half_angle: 0.5235987755982988  # half-width of the front-wall sector [rad].
      front_range: 6.0  # farthest range considered for the wall ahead [m].
      max_front_obliquity: 1.0471975511965976  # largest angle between the front wall's normal and the heading [rad].
      range_max: 30.0  # beams beyond this are dropouts [m].
      track_wall: true  # keep following the previous scan's wall past a recess (see the module docstring).
      track_gate: 0.15  # band around the prior wall line for its inliers, and the distance change above which a parallel f...
      track_max_angle: 0.2617993877991494  # largest angle between the fresh fit and the prior for them to count as parallel lines (a recess) ...
      track_max_age: 0.25  # a prior older than this (stamp difference) is not used [s].
      track_range: 4.0  # the prior's wall is looked for up to this range (or the side fit's range cut, if larger) [m]: pas...
    safety:
      stopping:
        model: "physics"  # "seed" or "physics".
        min_distance: 0.3  # seed floor d_min [m] (0.3 in the report).
        time_gain: 0.5  # seed slope k [s] (0.5 in the report).
        d0: 0.2  # physics standstill margin [m].
        reaction_time: 0.15  # physics reaction (detection + actuation) time [s].
        brake_decel: 3.0  # physics braking deceleration, positive [m/s^2].
      side_distance: 0.05  # minimum lateral clearance of the body [m].
      lateral_margin: 0.05  # front zone half-width beyond the body half-width [m].
      blind_fraction: 0.5  # fraction of unusable front-cone beams that counts as blind (0..1].
      release_margin: 0.1  # extra clearance needed to release a stop [m].
      release_time: 0.2  # the clearance must hold this long before release [s].
      range_max: 30.0  # beams beyond this are ignored [m].
      min_object_width: 0.02  # the narrowest object the car must stop for [m]; a return counts only when it has the beams such a...
      predict_movers: true  # moving objects are tracked (safety.movers) and the car stops before one could meet it while it st...
    mpc:
      horizon_steps: 20  # N, number of steps (>= 2). Ignored when time_steps is given.
      horizon_time: 2.0  # T = sum of the steps [s]. 2.0 s covers, at 4 m/s, the seed stopping distance (2.0 m) plus a 90 de...
      dt_ratio: 4.0  # last step / first step [-] (>= 1); steps grow linearly.
      w_lateral: 30.0  # (the LiDAR's lateral offset from the reference path, the path at the desired distance from the wa...
      w_steering: 1.0  # steering angle^2 [1/(rad^2 s)].
      w_steering_rate: 0.05  # steering rate^2 in the benchmarks' closed-loop cost (benchmarks.scenarios.Run.cost) [s/rad^2]; th...
      w_speed: 2.0  # (speed - commanded velocity)^2 [s/m^2].
      w_accel: 0.1  # acceleration^2 [s^3/m^2].
      terminal: "riccati"  # "riccati" (the discrete LQR cost-to-go of the lateral dynamics at the commanded velocity and the ...
      terminal_factor: 5.0  # diagonal terminal weight = factor x stage weight [s].
      slack_l1: 30.0  # exact L1 penalty on soft-constraint violations [1/m].
      slack_l2: 300.0  # L2 penalty on soft-constraint violations [1/m^2].
      max_decel: 3.0  # largest planned deceleration, positive [m/s^2] (also capped by vehicle.max_decel).
      delay: 0.02  # compute + actuation latency; the initial state is propagated by it with the current command befor...
      integrator_substeps: 1  # RK4 sub-steps per horizon step.
      solver: "piqp"  # the QP solver, "piqp" (default: PIQP's proximal interior point, mpc_wall.qp_backends.PIQPBackend)...
      max_iter: 4000  # iteration cap per solve (OSQP's ADMM; PIQP takes min(max_iter, PIQPBackend.MAX_ITER = 100)).
      time_limit: 0.01  # OSQP's wall-clock cap per solve [s]. PIQP has none: its iteration cap bounds a solve.
      eps_abs: 0.0001  # the solver's tolerances (both solvers').
      eps_rel: 0.0001  # the solver's tolerances (both solvers').
      rho: 0.1  # OSQP's ADMM step size (its default) [-].
      adaptive_rho: true  # let OSQP adapt rho during a solve. On: measured on mpc_v1 (the previous MPC, since deleted), a fi...
      check_termination: 10  # OSQP checks convergence every this many iterations (the least number of iterations of a solve). M...
      max_shifted_steps: 3  # consecutive failed solves answered from the shifted previous plan ("mpc_shifted") before the PD l...
      max_pd_steps: 40  # further failed solves answered by the PD law ("pd_fallback") before the car stops ("stop").
    reference:
      sector_max: 2.356194490192345  # the followed side's points are taken from the heading up to this angle towards the side (> pi/2 l...
      ahead_angle: 0.7853981633974483  # ... and also from the heading up to this angle towards the other side: the wall ahead at an insid...
      max_range: 6.0  # points farther from the LiDAR than this are not offset [m].
      reliable_range: 4.0  # a path end nearer to the LiDAR than this is a stop point (the car cannot see on); beyond it the e...
      point_spacing: 0.25  # the scan outline is resampled at most this far apart before offsetting (closer when d is small: h...
      normal_points: 2  # the local normal of a point is taken from the outline points this many samples either side (withi...
      jump_distance: 0.3  # consecutive returns farther apart than this, on a line within 90 deg - max_incidence of the beam ...
      max_incidence: 1.4835298641951802  # a chord between consecutive returns more oblique to the surface normal than this (seen from the L...
      clearance_tolerance: 0.05  # an offset point closer than desired_distance - this to any return is dropped [m].
      bridge_gap: 4.0  # a gap in the followed wall up to this wide, with the wall going on beyond it (a doorway, a side o...
      fan_angle: 1.5707963267948966  # around a visible wall end the offset turns by this angle about the end (arc of radius d) [rad].
      link_distance: 0.3  # offset points this close continue the path across dropped points or from one surface to another [m].
      spacing: 0.1  # the path is resampled at this spacing [m].
      smoothing: 0.15  # Gaussian smoothing of the path (noise) [m].
      curvature_passes: 2  # passes of a wider smoothing where the path bends more sharply than 1 / R_min [-].
      min_length: 0.3  # a shorter path is not valid [m].
      max_length: 8.0  # the path is cut at this length [m].
      lateral_accel: 3.0  # the speed profile keeps v^2 |kappa| <= this [m/s^2].
      decel: 2.0  # the speed profile slows down at most this hard towards a slower stretch [m/s^2].
      body_margin: 0.05  # a path point closer to a return than half the body width plus this is an obstacle on the path [m].
      method: "offsets"  # how the path at distance d is traced (mpc_wall.reference): "offsets" (the default), each outline ...
    pursuit:
      lookahead_gain: 0.5  # k_v, lookahead per measured speed [s].
      lookahead_min: 0.6  # L_min, shortest lookahead [m].
      lookahead_max: 2.5  # L_max, longest lookahead [m].
    corridor:
      halfplanes: 4  # M, half-planes per stage separating the body from the scan points [-] (>= 1).
      reach: 1.0  # scan points farther than this from the body at a stage's guess pose give no half-plane [m] (> 0).
      margin: 0.02  # clearance kept beyond the safety monitor's side distance [m] (>= 0).
      arc_margin: 0.02  # the front zone's free length kept beyond the stopping distance, on top of the monitor's release m...
      w_progress: 0.0  # reward per metre of path travelled by the horizon's end [1/m] (>= 0); 0 = speed tracking only.
      guess: "pursuit"  # the linearisation trajectory: "pursuit" (the pure-pursuit rollout on this scan's path, every scan...
      w_heading: 3.0  # (heading - the path's tangent angle, unwrapped along the path)^2 [1/(rad^2 s)] (>= 0).
      w_steering_rate: 0.5  # steering rate^2 [s/rad^2] (> 0: the Riccati terminal cost needs it).
      predict_time: 2.0  # moving objects (safety.movers) are predicted at their velocity for up to this long [s] (>= 0): th...

safety_controller:
  ros__parameters:
    scan_topic: "/scan"  # LaserScan input topic (read-only)
    command_topic: "/vesc/low_level/ackermann_cmd"  # the command actually going to the motors, for the speed (read-only)
    autonomy_topic: "/drive"  # the autonomy's command, for the speed a stop at rest is released for; '' = none (read-only)
    safety_topic: "/vesc/low_level/input/safety"  # the mux's safety input (read-only)
    drive_frame_id: "base_link"  # frame_id of the stop commands (read-only)
    vehicle_preset: "mit_racecar"  # vehicle geometry: mit_racecar or f1tenth (read-only)
    odom_topic: "/odom"  # nav_msgs/Odometry input: the measured speed (MIT car: /vesc/odom); '' = none (read-only)
    odom_timeout: 0.2  # odometry older than this is not used [s] (read-only)
    scan_timeout: 0.15  # no scan for this long -> stop [s] (6 scans at 40 Hz)
    safety:
      stopping:
        model: "physics"  # "seed" or "physics".
        min_distance: 0.3  # seed floor d_min [m] (0.3 in the report).
        time_gain: 0.5  # seed slope k [s] (0.5 in the report).
        d0: 0.2  # physics standstill margin [m].
        reaction_time: 0.15  # physics reaction (detection + actuation) time [s].
        brake_decel: 3.0  # physics braking deceleration, positive [m/s^2].
      side_distance: 0.05  # minimum lateral clearance of the body [m].
      lateral_margin: 0.05  # front zone half-width beyond the body half-width [m].
      blind_fraction: 0.5  # fraction of unusable front-cone beams that counts as blind (0..1].
      release_margin: 0.1  # extra clearance needed to release a stop [m].
      release_time: 0.2  # the clearance must hold this long before release [s].
      range_max: 30.0  # beams beyond this are ignored [m].
      min_object_width: 0.02  # the narrowest object the car must stop for [m]; a return counts only when it has the beams such a...
      predict_movers: true  # moving objects are tracked (safety.movers) and the car stops before one could meet it while it st...

drive_mux:
  ros__parameters:
    input_names: ["teleop", "safety", "navigation"]  # input names, unique (read-only)
    input_topics: ["/vesc/low_level/input/teleop", "/vesc/low_level/input/safety", "/drive"]  # input topics, one per name (read-only)
    input_priorities: [100, 50, 10]  # input priorities, higher wins [-] (read-only)
    input_timeouts: [0.2, 0.2, 0.2]  # an input is live this long after its last message [s] (read-only)
    output_topic: "/vesc/low_level/ackermann_cmd"  # output topic (read-only)
    output_frame_id: "base_link"  # frame_id of the output when no input is live (read-only)
    rate: 50.0  # output rate [Hz] (read-only)

sim_bridge:
  ros__parameters:
    scan_topic: "/scan"  # LaserScan output topic (read-only)
    odom_topic: "/odom"  # Odometry output topic (read-only)
    drive_topic: "/vesc/low_level/ackermann_cmd"  # AckermannDriveStamped command input (read-only)
    initialpose_topic: "/initialpose"  # PoseWithCovarianceStamped reset input (read-only)
    laser_frame_id: "laser"  # frame of the scans (read-only)
    map_frame_id: "map"  # the world frame; map -> odom is the identity (REP 105) (read-only)
    odom_frame_id: "odom"  # frame of the odometry pose (REP 105) (read-only)
    base_frame_id: "base_link"  # child frame of the odometry (rear axle) (read-only)
    vehicle_preset: "mit_racecar"  # vehicle: mit_racecar or f1tenth (read-only)
    scenario: "loop_right"  # world and start from sim.scenarios; empty = map / segments (read-only)
    map: ""  # without a scenario: shipped map name or map YAML path (read-only)
    segments: [0.0]  # without scenario and map: walls, flat x0, y0, x1, y1, ... [m] (read-only)
    boxes: [0.0]  # extra static boxes: flat cx, cy, length, width, ... [m] (read-only)
    lidar_preset: ""  # LiDAR: mit_sim or hokuyo_ust10lx; empty = the scenario's (read-only)
    noise_std: -1.0  # range noise standard deviation [m]; < 0 = the preset's (read-only)
    time_scale: 1.0  # simulated seconds per wall-clock second [-] (read-only)
    latency: 0.02  # command -> actuator delay [s] (read-only)
    command_timeout: 0.5  # a command older than this counts as zero speed [s] (wall clock)
    seed: 0  # random seed of the measurement noise (read-only)
    publish_tf: true  # publish odom -> base_link on /tf, map -> odom and base_link -> laser on /tf_static (needs tf2_msg...

# Simulation configuration: rendered camera, simulated Go2 on loopback Zenoh.
# Every key is optional; omitted keys take the defaults documented in go2_safety/config/.
# Units: metres [m], seconds [s], radians [rad].
name: sim

arena:
  origin: [0.0, 0.0]          # lower-left corner of the grid in the world [m]
  size: [3.6, 3.6]            # grid extent x, y [m] (120 x 120 cells at 0.03 m)
  resolution: 0.03            # cell size [m/cell]
  safe_region: [0.05, 0.05, 3.55, 3.55]   # walls bound this rectangle (xmin, ymin, xmax, ymax) [m]
  goal: [1.75, 2.75]          # hold position of the paper's experiment [m]

footprint:                    # Go2 body, inflated: a = margin*L/2, b = margin*W/2
  length: 0.74                # L [m]
  width: 0.37                 # W [m]
  margin: 1.35                # m [-]
  exponent: 2.0               # superellipse p [-]
  yaw_conservative: true      # cover every yaw (single-integrator planner has no yaw)

camera:
  source: sim                 # frames rendered from the simulated world
  width: 640                  # [px]
  height: 480                 # [px]
  fps: 60.0                   # [1/s]

perception:                   # the dodgeball scene (configs/scenarios/dodgeball.yaml); for another
                              # scenario go2_safety.scene.configure_for_scenario derives these
  segmenter: prompt           # prompt | background | cnn
  decode_scale: 2             # work at 320 x 240 (JPEG decoded directly at half size)
  positive_prompts: [[312.1, 447.9]]   # the ball held on the ramp in the first frame [px]
  negative_prompts: [[240.7, 273.2], [313.1, 117.4], [338.8, 407.9], [102.9, 239.5], [415.1, 188.9]]
  static_polygons:            # the ramp's footprint [m]
    - [[1.55, 0.75], [1.95, 0.75], [1.95, 0.23], [1.55, 0.23]]
  obstacle_height: 0.11       # ball centre height [m]

controller:
  kind: mpc-dcbf              # mpc-dcbf | mpc (alpha = 0) | dcbf-op (safety filter)
  horizon: 20                 # N [steps]
  dt: 0.05                    # [s]
  alpha: 0.8                  # DCBF decay [-], in [0, 1)
  v_max: 1.5                  # input bound per axis [m/s]

bridge:
  mode: peer
  listen: []
  connect: ["tcp/127.0.0.1:7447"]   # loopback: the simulated Go2 listens here
  rate_hz: 100.0              # Move stream rate [Hz]
  stale_s: 0.2                # stop when the planner is silent this long [s]
  state_stale_s: 0.2          # stop when the robot state is this old [s]
  key_preset: zenoh-bridge-dds  # rt/api/sport/request, rt/sportmodestate (ros2dds: no rt/ prefix)
  sim:                        # the simulated Go2 (go2-safety sim-go2, experiments)
    lag_s: 0.15               # first-order velocity tracking time constant [s]
    latency_s: 0.02           # request -> actuation delay [s]
    accel_limit: 3.0          # linear acceleration bound [m/s^2]
    hold_s: 1.0               # the Go2 keeps the last Move this long [s]
    rate_hz: 200.0            # SportModeState_ rate [Hz]
    odom_origin: [0.8, -0.4, 0.5]   # the odometry frame is offset and rotated from the arena [m, m, rad]

latency:                      # what the simulated closed loop charges (experiment dodgeball)
  camera_s: 0.020             # capture -> frame at the pipeline: exposure + readout + transport [s]
  compute: cpu                # cpu: each frame's measured pipeline CPU time | wall | budget (bit-reproducible)
  compute_budget_s: 0.015     # charged per frame when compute = budget [s]
  frame_queue: 1              # frames waiting while the pipeline is busy, oldest dropped: 1 = newest wins (as `run`'s FrameFeed)

recording:
  enabled: true
  out_dir: out/recordings

liveview:                     # --foxglove (the MCAP file is never throttled)
  max_rate_hz: {foxglove.Grid: 10.0}   # per topic or schema name [Hz]; channels not named (the camera) go at their rate

pose:                         # the robot's arena pose (never raw odometry)
  source: natnet              # natnet | aruco | zenoh | odometry (needs a registration) | truth (simulator only)
  stale_s: 0.1                # an older pose stops the robot through the watchdog [s]
  natnet:                     # OptiTrack Motive (sim-go2 --pose-source natnet serves a simulated one)
    server: 127.0.0.1         # Motive's address
    local: 127.0.0.1          # our interface
    multicast: false          # unicast (Motive's multicast: 239.255.42.99:1511)
    command_port: 1510
    rigid_body_id: 1
    mocap_to_arena:           # p_arena = Rz(yaw) A p_mocap + translation; A: Y-up (Motive default) -> Z-up
      up_axis: y
      yaw: 0.0                # [rad]
      translation: [0.0, 0.0, 0.0]   # mocap origin in the arena [m]
  aruco:                      # marker on the robot's back, seen by the overhead camera
    dictionary: DICT_4X4_50
    marker_id: 7
    size_m: 0.22              # black square side [m]
    height_m: 0.40            # above the floor [m]
  sim:                        # what the simulated Motive adds to the true pose
    position_noise_m: 0.0005  # [m] per axis, 1 sigma
    yaw_noise_rad: 0.002      # [rad]
    latency_s: 0.005          # exposure -> transmit [s]

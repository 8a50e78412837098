# The paper's Go2 experiment (Sec. V, Fig. 5) with the authors' own parameters, simulated.
#   go2-safety config check configs/paper.yaml
#   go2-safety experiment dodgeball --config configs/paper.yaml --controller all --trials 20 --seed 0
# Sources: "DESIGN" = ../shared/DESIGN.md (facts from the authors' PoissonTRO code, sections
# "Poisson safety function" and "Controllers in the authors' Go2 code"); "paper" = the paper's
# section. Values marked "project" are not given by either source and keep the project's
# defaults (configs/sim.yaml). Units: metres [m], seconds [s], radians [rad].
name: paper

arena:
  origin: [0.036, 0.036]      # project: the authors' 3.528 m grid centred on the simulated 3.6 m arena [m]
  size: [3.528, 3.528]        # DESIGN: 120 x 120 cells of 0.0294 m [m]
  resolution: 0.0294          # DESIGN: cell edge [m/cell]
  safe_region: [0.085, 0.085, 3.515, 3.515]   # project: the walls as the grid maps them, 3.5 cm inside the simulated
                              # arena's (0.05 .. 3.55, configs/scenarios/dodgeball.yaml) so that two rows of wall cells
                              # lie on the grid and are buffered by the footprint like any obstacle (the grid border
                              # itself is h = 0 but is not buffered: with the true walls, only 1.4 cm of wall fits on
                              # this grid and the robot's body could reach them with h > 0) [m]
  goal: [1.75, 2.75]          # paper Sec. V: the robot holds (1.75 m, 2.75 m) [m]

footprint:                    # DESIGN: superellipse |x_b/a|^4 + |y_b/b|^4 <= 1, a = 1.2 * 0.80 / 2, b = 1.2 * 0.40 / 2
  length: 0.80                # DESIGN: L [m]
  width: 0.40                 # DESIGN: W [m]
  margin: 1.2                 # DESIGN: inflation factor [-]
  exponent: 4.0               # DESIGN: superellipse exponent [-]
  yaw_conservative: false     # DESIGN: one footprint at the robot's current yaw per solve, not a sweep over yaws

camera:
  source: sim                 # project: frames rendered from the simulated world
  width: 640                  # project [px]
  height: 480                 # project [px]
  fps: 60.0                   # paper Sec. V: "a persistent global image stream ... at 60 fps" [1/s]

perception:                   # project: the simulated dodgeball scene (as configs/sim.yaml; the experiment
                              # derives prompts and the ramp polygon from the scenario)
  segmenter: prompt           # project (the paper uses EfficientTAM, Sec. V)
  decode_scale: 2             # project
  positive_prompts: [[312.1, 447.9]]
  negative_prompts: [[240.7, 273.2], [313.1, 117.4], [338.8, 407.9], [102.9, 239.5], [415.1, 188.9]]
  static_polygons:            # project: the ramp's footprint [m]
    - [[1.55, 0.75], [1.95, 0.75], [1.95, 0.23], [1.55, 0.23]]
  obstacle_height: 0.11       # project: ball centre height [m]

poisson:
  forcing: guidance           # DESIGN: guidance-field forcing (Bahati et al.), as PoissonTRO computes it
  dh0: 1.0                    # DESIGN: guidance field scaled to magnitude dh0 = 1 m/m [m/m]
  slices: 11                  # DESIGN: 11 slices ... [-]
  slice_dt: 0.1               # DESIGN: ... at 0.1 s; dh/dt = (h_1 - h_0) / 0.1 s [s]
  threads: 2                  # project: the authors solved on a GPU; here both CPU cores share the slices [-]

controller:
  kind: mpc-dcbf              # paper Sec. V: the controller under test (--controller picks the baselines)
  horizon: 10                 # DESIGN: N = 10 steps (the 11 slices)
  dt: 0.1                     # DESIGN: 0.1 s per step [s]
  alpha: 0.9231               # DESIGN: alpha = exp(-0.8 * 0.1) = 0.92312 per step [-]; mpc uses 0 (DESIGN, paper Sec. II-B)
  sqp_iters: 5                # DESIGN: 5 SQP iterations per solve on OSQP, h linearised around the previous plan
  backend: osqp               # DESIGN: OSQP
  replan: tick                # PoissonTRO src/main.cpp: the MPC re-solves on a 4 ms timer from the newest OptiTrack
                              # pose on the newest h, between frames (its own callback group); here at every Move
                              # tick (bridge.rate_hz), the command streamed on the next tick
  q_pos: 1.0                  # PoissonTRO inc/mpc_cbf.h: Px = I, the stage cost on position error [1/m^2]
  q_terminal: 20.0            # DESIGN / inc/mpc_cbf.h: terminal weight 20x the stage weight (20 * q_pos) [1/m^2]
  r_vel: 1.0                  # PoissonTRO inc/mpc_cbf.h: Pu = I, the stage cost on velocity [s^2/m^2]
  v_max: 1.5                  # project: input bound per axis [m/s] (the authors' QP has none; the bridge clamps to the Go2's limits)
  warm_start: blend           # DESIGN: warm start = 0.5 * previous plan + 0.5 * straight line to the goal ...
  warm_start_blend: 0.5       # DESIGN: ... weight 0.5 on the previous plan [-]
  warm_start_noise: 0.05      # DESIGN: ... plus a uniform random offset of up to 0.05 m (breaks the head-on symmetry) [m]
  seed: 0                     # project: seed of that offset (reproducible runs) [-]
  dcbf_op_form: closed-form   # DESIGN: DCBF-OP as run on the robot, a closed-form single-constraint CBF filter
  kp: 0.5                     # DESIGN: nominal v = 0.5 (goal - p), P gain 0.5 1/s [1/s]
  nominal: p                  # DESIGN / paper Sec. V: "a proportional nominal controller"
  cbf_gain: 0.8               # DESIGN: a = grad h . v + dh/dt + 0.8 h - |grad h|^2 / 100 [1/s]
  issf: true                  # DESIGN / paper footnote 13: the ISSf-CBF term is on for DCBF-OP
  issf_epsilon: 100.0         # DESIGN: the ISSf term is -|grad h|^2 / 100 [s/m]

bridge:                       # project: loopback Zenoh to the simulated Go2 (as configs/sim.yaml)
  mode: peer
  listen: []
  connect: ["tcp/127.0.0.1:7447"]
  rate_hz: 100.0              # project: Move stream rate [Hz]
  stale_s: 0.2                # project [s]
  state_stale_s: 0.2          # project [s]
  key_preset: zenoh-bridge-dds
  sim:                        # project: the simulated Go2's velocity tracking (paper Sec. V: the mismatch that matters)
    lag_s: 0.15               # project: first-order tracking time constant [s]
    latency_s: 0.02           # project: request -> actuation delay [s]
    accel_limit: 3.0          # project: linear acceleration bound [m/s^2]
    hold_s: 1.0               # project: the Go2 keeps the last Move this long [s]
    rate_hz: 200.0            # project: SportModeState_ rate [Hz]
    odom_origin: [0.8, -0.4, 0.5]   # project: the odometry frame is offset and rotated from the arena [m, m, rad]

latency:                      # project: what the simulated closed loop charges (as configs/sim.yaml; the paper's
                              # pipeline: 60 fps camera, GPU Poisson solve, OptiTrack pose)
  camera_s: 0.020             # project: capture -> frame at the pipeline: exposure + readout + transport [s]
  compute: cpu                # project: each frame's measured pipeline CPU time is charged
  compute_budget_s: 0.015     # project: charged per frame when compute = budget [s]
  frame_queue: 1              # project: the pipeline always takes the newest frame (as `run`

recording:
  enabled: true
  out_dir: out/recordings

pose:                         # paper Sec. V / DESIGN: "an overhead OptiTrack motion capture system" gives the pose
  source: natnet              # paper Sec. V: OptiTrack (NatNet); in simulation, the simulated Motive
  stale_s: 0.1                # project: an older pose stops the robot through the watchdog [s]
  natnet:
    server: 127.0.0.1         # project: the simulated Motive on loopback
    local: 127.0.0.1
    multicast: false
    command_port: 1510
    rigid_body_id: 1
  sim:                        # project: what the simulated Motive adds to the true pose (as configs/sim.yaml)
    position_noise_m: 0.0005  # [m] per axis, 1 sigma
    yaw_noise_rad: 0.002      # [rad]
    latency_s: 0.005          # exposure -> transmit [s]

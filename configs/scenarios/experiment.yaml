# The dodgeball experiment (paper Sec. V, Fig. 5): the scenario `go2-safety experiment dodgeball` runs by default.
# Every key is optional (defaults shown). World frame: x right, y up, z up; metres [m], seconds [s], radians [rad].
# A fixed-height ramp gives repeatable ball speeds: trials draw the foot speed from 2-4 m/s (the scene
# generator's default range is 1-6 m/s; `--speeds LO HI` runs other ranges, see README "Results").
safe_region: [0.05, 0.05, 3.55, 3.55]   # inner faces of the walls (= arena.safe_region) [m]
wall_thickness: 0.05          # [m]
wall_height: 0.25             # [m]
robot_start: [1.75, 2.75]     # hold position [m]
robot_yaw: 0.0                # body heading from +x [rad]
robot_size: [0.74, 0.37, 0.40]  # Go2 body length, width, top height [m]
ramp:
  foot: [1.75, 0.75]          # centre of the ramp's lower edge [m]
  heading: 1.5707963          # rolling direction, from +x [rad] (pi/2: toward the robot)
  height: 0.30                # top edge height [m]
  length: 0.60                # horizontal length [m]
  width: 0.40                 # [m]
ball:
  radius: 0.11                # dodgeball [m]
  inertia_ratio: 0.6666667    # I / (m r^2): thin shell [-]
  colour_bgr: [40, 40, 215]   # red [0-255]
foot_speed: 3.0               # ball speed at the ramp foot [m/s]
launch_offset: 0.0            # lateral release offset [m]
release_time: 0.25            # the ball is let go at this time [s]
rolling_friction: 0.03        # c_rr [-]
wall_restitution: 0.7         # [-]
gravity: 9.81                 # [m/s^2]
randomize:                    # ranges of ScenarioConfig.sample(seed) (record-scenario --seed)
  foot_speed: [2.0, 4.0]      # [m/s] speed at the ramp foot, uniform
  heading_jitter: 0.15        # [rad]
  launch_offset: 0.08         # [m]
render:
  exposure_s: 0.0041667       # shutter (motion blur) [s]
  noise_sigma: 3.0            # sensor noise [8-bit levels]
  vignetting: 0.25            # [-]
  light_gradient: 0.10        # [-]
  seed: 0                     # floor texture and noise seed [-]

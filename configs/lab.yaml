# Lab configuration: real overhead camera and the real Go2 behind zenoh-bridge-dds.
# Check it with:  go2-safety config check configs/lab.yaml
# Units: metres [m], seconds [s], radians [rad].
name: lab

arena:
  origin: [0.0, 0.0]
  size: [3.6, 3.6]
  resolution: 0.03
  safe_region: [0.05, 0.05, 3.55, 3.55]
  goal: [1.75, 2.75]

footprint:
  length: 0.74
  width: 0.37
  margin: 1.35
  exponent: 2.0

camera:
  source: opencv
  uri: "0"                    # OpenCV device index, a video file or an RTSP URL
  width: 640
  height: 480
  fps: 60.0
  # Replace with the output of `go2-safety calibrate` for your camera.
  floor_points:
    - {pixel: [80.0, 420.0], floor: [0.0, 0.0]}
    - {pixel: [560.0, 420.0], floor: [3.6, 0.0]}
    - {pixel: [560.0, 60.0], floor: [3.6, 3.6]}
    - {pixel: [80.0, 60.0], floor: [0.0, 3.6]}

perception:
  segmenter: prompt           # prompt | background | cnn
  # Click the ball and a few floor/ramp/wall/robot pixels on a frame (any image viewer shows
  # pixel coordinates) and list them here [px]; prompt_image: that frame (empty: first frame).
  positive_prompts: []
  negative_prompts: []
  prompt_image: ""
  static_polygons: []         # e.g. the ramp's footprint [[[x, y], ...]] [m]

controller:
  kind: mpc-dcbf
  horizon: 20
  dt: 0.05
  alpha: 0.8
  v_max: 1.0                  # conservative on the real robot [m/s]

bridge:
  mode: client
  connect: ["tcp/127.0.0.1:7447"]   # zenoh-bridge-dds on the robot computer (loopback by default)
  key_preset: zenoh-bridge-dds
  rate_hz: 100.0
  stale_s: 0.2
  vx_limit: [-1.0, 1.0]
  vy_limit: [-0.8, 0.8]
  estop:
    enabled: true
    interface: socketcan
    channel: can0
    action: damp

recording:
  enabled: true
  out_dir: out/recordings

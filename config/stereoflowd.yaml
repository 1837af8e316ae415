# stereoflowd configuration. Every key is optional; the values below are the defaults.
# Check a file with:  stereoflowd --check-config /etc/stereoflow/stereoflowd.yaml
# Reload the live tunables with SIGHUP (systemctl reload stereoflowd); other keys need a restart.
# Key by key: docs/configuration.md.

cameras:
  # calib.yaml of the rig (docs/formats.md). Empty: the synthetic scene's own calibration, or
  # SEQ/calib.yaml of a replay. Required for v4l2 cameras.
  calibration: ""
  left:
    source: synthetic        # synthetic | v4l2 | replay
    scenario: water_path     # synthetic: pouring scenario, or walking | walking_static (depth flow;
                             #   the default with service.pipeline depth_flow, 320x240 at 10 fps)
    seed: 1                  # synthetic: scene seed (both cameras the same)
    # slow_motion: 1         # synthetic pouring: play the scene k times slower (same frames
                             #   and skew, 60/k fps; for slow builds, docs/capture.md)
    # v4l2:
    #   device: /dev/v4l/by-path/pci-0000:00:14.0-usb-0:1:1.0-video-index0
    #   width: 640
    #   height: 480
    #   fps: 60
    #   pixel_format: auto   # auto | MJPG | YUYV | GREY
    #   buffer_count: 4
    #   controls: {exposure: manual, exposure_time_us: 4000, gain: 16}
    #   stall_timeout_s: 1.0
    #   reconnect_min_s: 0.1
    #   reconnect_max_s: 5.0
    # replay:
    #   sequence_dir: /var/lib/stereoflow/recordings/rec-20260101-120000
    #   realtime: true
    #   loop: false
    #   timestamps: recorded # recorded | monotonic
  right:
    source: synthetic
    scenario: water_path
    seed: 1

api:
  pub_endpoint: tcp://127.0.0.1:5555      # PUB: flow, flow.summary, status (ipc:// allowed)
  control_endpoint: tcp://127.0.0.1:5556  # ROUTER: control requests
  pub_hwm: 300                            # messages queued per subscriber before dropping (~2.5 s)
  publish_points: true                    # false: FlowFrames carry the summary only
  # CURVE on both sockets, needed to bind an address other hosts reach (docs/service.md):
  # security:
  #   server_secret_key_file: /etc/stereoflow/server.secret   # stereoflowctl keygen /etc/stereoflow/server
  #   authorized_keys_dir: /etc/stereoflow/clients            # one client .pub per file

service:
  pipeline: pouring              # pouring | depth_flow | both (depth flow on its own thread)
  camera_id: stereoflow          # Header.camera_id
  queue_depth: 4                 # capture -> flow queue per camera (frames, drop-oldest)
  status_period_s: 1.0           # status topic period (live)
  recordings_dir: /var/lib/stereoflow/recordings
  recorder_queue: 240            # pairs buffered for the recorder's writer thread
  recording_format: png          # png (lossless, replays match) | jpg
  recording_max_seconds: 3600    # a recording stops by itself after this, s (0: no limit)
  recording_max_bytes: 0         # ... after this many bytes of images + frames.csv (0: no limit)
  recording_min_free_bytes: 1073741824  # refuse / stop below this free space, bytes (0: no check)
  pair_wait_ms: 250              # how long a left frame waits for its right partner (ms)
  log_level: info                # error | warning | notice | info | debug (live)
  snapshot_timeout_s: 1.0        # GetSnapshot waits this long for the next pair

# The depth-flow pipeline (service.pipeline depth_flow | both). Frame: rectified left camera
# (x right, y down, z forward, metres). docs/configuration.md lists every key.
depth_flow:
  queue_depth: 2                 # pairs waiting for the depth-flow thread (drop-oldest, counted)
  thread_nice: 10                # the depth-flow thread yields the CPU to capture and pouring
  grid_step_px: 16               # depth_flow topic: one sample every 16 px
  max_frame_gap_s: 0.5           # frames further apart start a new chain (no flow)
  min_depth_m: 1.0               # nearest depth to see; with consistency.max_depth_m the working range
  disparity:
    matcher: bm                  # bm (the paper's box SAD) | sgbm
    num_disparities: 0           # px, multiple of 16; 0 = from the working range and the calibration
    block_size: 0                # px, odd; 0 = 15 for bm, 5 for sgbm
    uniqueness_ratio: 10         # %
    matcher_disp12_max_diff: 1   # px; the matcher's own left-right check (one pass), -1 off
    left_right_check: false      # explicit check on a 2nd mirrored pass (2x cost; paper §3.2)
    left_right_max_diff_px: 1.0
  flow:
    method: dis                  # dis | lucas_kanade
    dis_preset: ultrafast        # ultrafast | fast | medium
    dis_finest_scale: 1
    forward_backward_check: true
    forward_backward_max_diff_px: 1.0
  consistency:
    max_depth_m: 15.0
    max_disparity_change_px: 8.0
    max_speed_mps: 8.0
  ego_motion:
    source: auto                 # auto (odometry when it covers both frames, else estimated) | odometry | estimated
  objects:
    min_speed_mps: 0.35
    gate_sigmas: 3.0
    min_cells: 6
    min_points: 300
    min_extent_m: 0.2
  tracker:
    gate_m: 0.8
    confirm_hits: 3
    max_misses: 5
  avoidance:
    alpha: 1.0                   # weight on x (right)
    beta: 1.0                    # weight on y (down)
    gamma: 1.0                   # weight on z (forward)
    robot_position_m: [0, 0, 0]  # where the potential is evaluated, camera frame
    horizon_s: 0.0               # look-ahead along the relative velocity (0 = one frame)
    moving_only: false
    max_range_m: 10.0

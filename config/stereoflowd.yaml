# stereoflowd configuration. Every key is optional; the values below are the defaults.
# Check a file with:  stereoflowd --check-config /etc/stereoflow/stereoflowd.yaml
# Reload the live tunables with SIGHUP (systemctl reload stereoflowd); other keys need a restart.
# Key by key: docs/configuration.md.

cameras:
  # calib.yaml of the rig (DESIGN.md format). Empty: the synthetic scene's own calibration, or
  # SEQ/calib.yaml of a replay. Required for v4l2 cameras.
  calibration: ""
  left:
    source: synthetic        # synthetic | v4l2 | replay
    scenario: water_path         # synthetic: pouring scene scenario
    seed: 1                  # synthetic: scene seed (both cameras the same)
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
  pub_hwm: 1000                           # messages queued per subscriber before dropping
  publish_points: true                    # false: FlowFrames carry the summary only

service:
  camera_id: stereoflow          # Header.camera_id
  queue_depth: 4                 # capture -> flow queue per camera (frames, drop-oldest)
  status_period_s: 1.0           # status topic period (live)
  recordings_dir: /var/lib/stereoflow/recordings
  recorder_queue: 240            # pairs buffered for the recorder's writer thread
  recording_format: png          # png (lossless, replays match) | jpg
  pair_wait_ms: 250              # how long a left frame waits for its right partner (ms)
  log_level: info                # error | warning | notice | info | debug (live)
  snapshot_timeout_s: 1.0        # GetSnapshot waits this long for the next pair

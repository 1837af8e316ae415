cameras:
  left: {source: replay, sequence_dir: /tmp/seq, loop: true}
  right: {source: replay, sequence_dir: /tmp/seq}
pipeline:
  preset: paper
  stereo_decimation: 2
roi:
  cones: [{apex: [0.01, -0.02, 0.17], axis: [0, 0, -1], half_angle_deg: 30, length_m: 0.30, apply: image}]
  boxes: [{min: [-0.15, -0.15, -0.02], max: [0.15, 0.15, 0.20]}]
  exclusions: [{min: [0.2, -0.05, 0.0], max: [0.4, 0.05, 0.3]}]
service: {log_level: debug, status_period_s: 0.5, pair_wait_ms: 100}

cameras:
  calibration: /etc/stereoflow/calib.yaml
  left:
    source: v4l2
    device: /dev/v4l/by-path/pci-0000:00:14.0-usb-0:1:1.0-video-index0
    width: 640
    height: 480
    fps: 60
    format: mjpeg
    controls: {exposure_auto: manual, exposure_absolute: 100, gain: 10}
  right:
    source: v4l2
    device: /dev/video2
api: {pub_endpoint: "ipc:///run/stereoflow/pub.sock", publish_points: false}

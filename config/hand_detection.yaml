# Hand detection node (dsposer_ros/nodes/hand_detection.py).
/**:
  ros__parameters:
    mode: simulated_fov           # simulated_fov | device | video
    world_frame: world
    head_topic: /hmd/pose
    output_topic: /hands/observations
    head_tolerance_s: 0.02
    fov:
      cone_deg: 90.0              # full cone angle around the headset's forward (x) axis
      camera_horizontal_deg: 0.0  # > 0 (with vertical) adds a rectangular camera field of view
      camera_vertical_deg: 0.0
      camera_pitch_down_deg: 0.0
    device:
      min_confidence: 0.5
      apply_fov: false

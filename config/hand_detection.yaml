# Hand detection node (dsposer_ros/nodes/hand_detection.py).
/**:
  ros__parameters:
    mode: simulated_fov           # simulated_fov | device | video
    world_frame: world
    head_topic: /hmd/pose
    output_topic: /hands/observations
    head_tolerance_s: 0.02
    queue_depth: 100              # head poses and hands queued in each reader; live.yaml: 30
    head_wait_s: 1.0              # hands wait for the head stream to pass their stamp; only if no
                                  # head pose comes for this long (steady time) are they gated with
                                  # the poses there are
    fov:
      cone_deg: 90.0              # full cone angle around the headset's forward (x) axis
      camera_horizontal_deg: 0.0  # > 0 (with vertical) adds a rectangular camera field of view
      camera_vertical_deg: 0.0
      camera_pitch_down_deg: 0.0
    device:
      min_confidence: 0.5
      apply_fov: false
    video:                        # mode video (dsposer_ros/nodes/video_hands.py)
      image_topic: /camera/image_raw
      camera_info_topic: /camera/camera_info
      compressed: false           # true: subscribe to <image_topic>/compressed (jpeg/png)
      queue_depth: 30             # images queued for the detector; overflow counted as lost
      camera_in_head: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]  # x y z qx qy qz qw in the headset frame
      # bags/bandai_test_egocentric: [0.1, 0.0, 0.08, 0.0, 0.300706, 0.0, 0.953717] (35 deg down)
      min_confidence: 0.5
      tracking: true
      publish_orientation: false  # video rotations are noisy and in the detector's hand frame:
                                  # position only, for the imputation model hand_imputer_position
      # Guided search (DSPoser Sec. 3.1): use the imputed hands to decide where to look.
      guided: false               # subscribe to guided_topic; skip the palm detector on frames
                                  # where both hands are confidently predicted out of view
      guided_topic: /hands/imputed
      guided_n_sigma: 3.0         # a predicted hand's box covers n sigma (+ 10 cm hand radius)
      guided_max_age_s: 0.5       # older predictions are not used (whole-frame search)
      guided_hand_speed: 1.0      # m/s: sigma grows by speed x age of the prediction
      guided_full_search_interval: 10  # whole-frame search at least every N frames
      guided_search_regions: false  # also search predicted boxes of hands not found last frame:
                                    # finds more hands, ~1.5-3x the time on such frames, and can
                                    # label a second partial detection of one hand as the other

# headset_input: a headset driver's poses -> /hmd/pose and /hands/device in REP 103.
# Run `dsposer check-input --topic <driver head topic>` first: it tells which convention it is.
headset_input:
  ros__parameters:
    convention: rep103          # rep103, openxr, steamvr or unity
    hands_convention: ""        # the hands' where another driver gives them; empty: convention
    head_input_topic: /headset/head
    left_hand_topic: ""         # PoseStamped of each hand; empty: no hands
    right_hand_topic: ""
    head_output_topic: /hmd/pose
    hands_output_topic: /hands/device
    world_frame: world
    hand_tolerance_s: 0.05
    hand_wait_s: 0.1
    calibration_s: 3.0          # stand still this long at the start (0: trust the tracking space)
    wearer_head_height_m: 1.6   # used when the tracking space has no floor (OpenXR LOCAL)
    align_forward: false
    # At most 150 head poses a second go on (one per 1/150 s slot of their stamps, the rest
    # counted as skips): the models run at 30 fps, and a 250 Hz head outran the body generator
    # on 2 cores (README, readers drained). 30-120 Hz drivers pass whole. 0: every pose.
    max_rate_hz: 150.0

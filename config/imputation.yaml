# Imputation node (dsposer_ros/nodes/imputation.py). Every parameter is declared with a description:
# `ros2 param describe /imputation <name>` on a native install.
/**:
  ros__parameters:
    model: hand_imputer           # bundled: hand_imputer (position + 6D rotation) | hand_imputer_position
    model_dir: ""                 # a model folder of your own; overrides `model`
    world_frame: world
    frame_rate_hz: 30.0           # the model's frame rate (Bandai mocap: 30 fps)
    window: 0                     # T_w frames; 0 = the model's (40)
    stride: 20                    # T_s: publish every 20 frames (the paper's one-sample setting)
    min_frames: 10                # publish partial windows once 10 frames exist
    max_hand_latency_s: 1.0       # frames wait for the hand stream to pass their stamp; only if no
                                  # hands come for this long (steady time) are they released unseen
    max_gap_s: 0.5                # longer gaps in the head stream reset the window
    head_queue_depth: 100         # head poses queued in the reader; live.yaml: 30
    catch_up_lag_s: 0.0           # live.yaml: 0.25 (stride 1 only); 0: every due window (exact
                                  # offline replay)
    catch_up_max_skip: 10         # windows left out in a row at most while catching up
    interpolation_blend: true     # blend the network's mean with interpolation by their variances
                                  # (where the model has a fitted blend); false: the network alone
    observation_check: true       # where a hand was seen in 2+ runs, check the blend's variances on
                                  # every second run hidden (one more batch row); false: as fitted
    head_regressor_blend: false   # true: hands unseen in the window lean on a head-only regressor;
                                  # better on the Bandai test datasets, worse on held-out styles
                                  # (models/hand_imputer/model_card.md)
    threads: 2
    execution_provider: cpu       # cuda / tensorrt need onnxruntime-gpu; a missing one falls back to the CPU
    head_topic: /hmd/pose
    hands_topic: /hands/observations
    output_topic: /hands/imputed
    autostart: true
    retry_configure_s: 5.0

# Body generator node (dsposer_ros/nodes/body_generator.py). Every parameter is declared with a
# description: `ros2 param describe /body_generator <name>` on a native install.
/**:
  ros__parameters:
    # bundled: body_generator (DSPoser: VQ-VAE + discrete diffusion, 1 step x 4 samples, ~9 ms a
    # window on 2 cores) | body_regressor (the deterministic regression baseline, ~1.5 ms)
    model: body_generator
    model_dir: ""                 # a model folder of your own; overrides `model`
    num_samples: 0                # samples averaged per window; 0 = the model's default
    steps: 0                      # diffusion sampling steps; 0 = the model's default
    guidance: ""                  # mean | sample | dropout | embedding; empty = the model's
    uncertainty: ""               # aleatoric | epistemic | total; empty = the model's
    seed: 0
    threads: 1                    # onnxruntime threads (the graph's processes share the cores)
    world_frame: world
    body_id: wearer               # BodyPose.body_id; TF frames body_wearer, <joint>_wearer
    frame_rate_hz: 30.0           # the models' frame rate (the imputer's frames)
    execution_provider: cpu       # cuda / tensorrt need onnxruntime-gpu; a missing one: the CPU
    carry_ahead: 0.5              # head poses up to 0.5 periods past a window's newest frame
                                  # are answered from it (the nearest frame); live.yaml: 0.75
    max_body_rate_hz: 0.0         # 0: a body for every head pose; live.yaml: at most 150 a second
    revise_frames: 0              # diffusion: shared frames keep their codes (revising the
                                  # newest ones measured worse: model card)
    chain_context: true           # each window given the previous one's codes; false: afresh
                                  # (live.yaml: false, README)
    coupled_sampling: false       # diffusion: samples draw at fixed quantiles, not fresh random
                                  # numbers (afresh windows agree; live.yaml: true)
    decode_expected: false        # diffusion: publish the expected codes' decoding, not the
                                  # samples' mean (no sampling flicker; samples give the spread)
    refine: true                  # diffusion: correct the body with the body refiner (model
                                  # card; val 2.62 -> 2.19 cm); false: the paper's pipeline
    blend_frames: 5               # fade a new window's disagreement at its border over 5 frames
    smoothing_min_cutoff_hz: 0.0  # One Euro smoothing of the joints relative to the head: off
                                  # here (exact offline scoring); live.yaml: 1.0 (less flicker)
    smoothing_beta: 2.0           # cut-off rises by beta x joint speed (m/s): little lag when fast
    smoothing_derivative_cutoff_hz: 5.0
    catch_up_lag_s: 0.0           # live.yaml: 0.25 (head poses that came late in a burst: no body)
    history_s: 5.0                # head poses kept for windows still to come
    max_head_wait_s: 1.0          # a window waits for its head poses; dropped after 1 s of silence
    head_queue_depth: 1000        # head poses queued in the reader (a window needs its frames')
    max_pending_windows: 8
    window_queue_depth: 50        # windows queued while one is generated; live.yaml: 1 (only the
                                  # newest waits: a busy moment costs a window, not latency)
    publish_tf: true              # world -> body_<id> -> pelvis_<id> -> ... on /tf
    head_topic: /hmd/pose
    imputed_topic: /hands/imputed
    output_topic: /body/pose
    markers_topic: /body/markers
    autostart: true
    retry_configure_s: 5.0

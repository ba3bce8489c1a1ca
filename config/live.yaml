# Live mode (`dsposer up --params-file config/live.yaml`, and what `dsposer bench-graph` runs):
# a hand window for every model frame (a window ending at the newest frame), so the body
# generator answers every head pose as it comes instead of in groups of T_s = 20 frames.
# Offline replay keeps the paper's T_s = 20 (config/imputation.yaml).
hand_detection:
  ros__parameters:
    # Every reader keeps 0.5 s at 60 Hz (offline: 100): of a burst the newest messages, the rest
    # lost in the reader (counted as lost before the node) instead of taken one by one, 1-2 ms
    # each on 2 busy cores, before the present (`dsposer soak`; README, bursts).
    queue_depth: 30
    # Video mode: the detector works on the newest image; images it could not take in time are
    # superseded (counted as such), not queued: on a 2-core VM where it did not keep up with 30
    # images a second they waited 0.23-0.33 s in its reader (README, video mode).
    video.queue_depth: 1
imputation:
  ros__parameters:
    stride: 1
    head_queue_depth: 30          # as hand detection's readers
    # After a gap (a take start) publish from the first frame on: with 10 (offline) the first
    # head poses of every take wait up to 0.3 s for their body. The cost: the first 20 frames
    # are answered from short windows, MPJPE 6.6 / 6.4 / 5.1 cm in frames 0-4 / 5-9 / 10-19
    # against 5.9 / 5.5 / 4.9 with 10 (later frames alike, 3.7; walking starts worst, 10.3
    # against 6.4); `python -m dsposer_ros.evaluation.take_start`, docs/benchmarks/take_start.json.
    min_frames: 1
    # Working through a backlog (a burst of held-back input), the windows a newer one supersedes
    # at once are left out (at most 10 in a row; the body generator keeps only the newest
    # window anyway): frames 0.25 s further behind than usual while the stamps come over twice
    # as fast as real time (inference/catch_up.py). Ordinary detection lag, a bag played as fast
    # as possible or slowly, and a hand stall's deadline leave every window in. With it on, the
    # windows that fall due while input that waited in the readers is handled give way to the
    # newest, so a machine too slow for a window per frame sheds windows instead of queueing
    # them (60 Hz on a slow 2-core VM: p95 head pose to body ~1.2 s -> ~0.3 s; README).
    catch_up_lag_s: 0.25
body_generator:
  ros__parameters:
    # Head poses between two model frames (60 / 90 Hz heads) get the newest body carried with the
    # head at once, instead of waiting a period for the next frame's window.
    carry_ahead: 0.75
    # At most 150 bodies a second: a head stream faster than that (250 Hz trackers, a 1 kHz
    # trajectory) gets a body in every 1/150 s slot of its stamps, the rest counted as skips
    # (`skipped: head pose above max_body_rate_hz`); 30-120 Hz heads get one for every pose.
    # Without it a 250 Hz head outran the generator on 2 cores (README, readers drained).
    max_body_rate_hz: 150.0
    # Windows that come while one is generated give way to the newest (counted on /diagnostics
    # as "superseded by a newer window"): live windows overlap, so it answers their frames, and
    # a busy moment costs a window instead of queueing latency (60 Hz on 2 cores, same machine
    # and hour, 3 runs each: after each take's first 0.5 s p99 80-159 ms with 1, 251-384 with 50).
    window_queue_depth: 1
    # A burst (held-back head poses all at once): those that arrived 0.25 s later than head
    # poses usually do get no body (skips on /diagnostics), so the generator goes on to the
    # present instead of publishing the backlog first; poses that came on time always get one
    # (inference/body_catch_up.py; a bag played slowly or as fast as possible loses none).
    catch_up_lag_s: 0.25
    # The head reader keeps 100 poses (offline: 1000): a burst's oldest are lost in the reader
    # instead of taken one by one, yet a graph that lags on a loaded machine keeps every pose
    # that came on time (30, as upstream, lost 20-379 of 2072 at 1x there; `dsposer
    # bench-graph --head-hz 60`, README). Head poses it lost are interpolated inside a window,
    # and a window missing its oldest ones is generated from its frames after them.
    head_queue_depth: 100
    # Every window generated afresh (a chained window keeps codes drawn when their frames were
    # newest, with the hands known then, and the denoiser follows them), its samples drawn at
    # fixed quantiles with the hands' mean as condition, so consecutive windows agree where
    # their code distributions do. Validation split, 90-degree cone, smoothed as below
    # (`dsposer sweep-smoothing --split val`, docs/benchmarks/smoothing_val_live_rows.json):
    # MPJPE 2.92 cm, jitter 1.63x the ground truth's; chained (the node's defaults) 3.25 cm /
    # 1.36x; afresh with independent draws 2.97 cm / 2.11x. Test subsets: README.
    chain_context: false
    guidance: mean
    coupled_sampling: true
    # The published body is the decoding of the expected codes under the denoiser's
    # distributions, not the mean of decoded draws: no sampling flicker (the draws still give
    # position_std, 4 draws), one decoding for the body. Validation, 90-degree cone, smoothed as
    # below (`dsposer sweep-smoothing --split val`, docs/benchmarks/smoothing_val_expected.json):
    # MPJPE 2.91 cm, jitter 1.22x the ground truth's (the 90th percentile take 2.7x), against
    # 2.92 cm / 1.26x (4.0x) for the mean of 16 draws (session 10) and 2.92 / 1.63x for 4.
    decode_expected: true
    num_samples: 4
    # That body corrected by the body refiner from the head and the imputed hands (the model
    # card): validation windows 2.57 -> 2.18 cm at these settings (the regressor: 2.32); the
    # live stream, smoothed as below, 2.91 unrefined -> 2.68 cm (1.17x the truth's jitter).
    refine: true
    # Stride-1 windows answer each frame from a window's newest frame, where independent samples
    # flicker: jitter 5.5x the ground truth's on the demo bag, 2.1x with this (MPJPE +0.07 cm;
    # `python -m dsposer_ros.evaluation.bench_body_stream --stride 1 --smoothing off
    # --smoothing 1:2:5`, per bag in the body generator's model card).
    smoothing_min_cutoff_hz: 1.0
    smoothing_beta: 2.0
    smoothing_derivative_cutoff_hz: 5.0

# Live mode (`dsposer up --params-file config/live.yaml`, and what `dsposer bench-graph` runs):
# a hand window for every model frame (a window ending at the newest frame), so the body
# generator answers every head pose as it comes instead of in groups of T_s = 20 frames.
# Offline replay keeps the paper's T_s = 20 (config/imputation.yaml).
imputation:
  ros__parameters:
    stride: 1
body_generator:
  ros__parameters:
    # Head poses between two model frames (60 / 90 Hz heads) get the newest body carried with the
    # head at once, instead of waiting a period for the next frame's window.
    carry_ahead: 0.75
    # Stride-1 windows answer each frame from a window's newest frame, where independent samples
    # flicker: jitter 5.5x the ground truth's on the demo bag, 2.1x with this (MPJPE +0.07 cm;
    # `python -m dsposer_ros.evaluation.bench_body_stream --stride 1 --smoothing off
    # --smoothing 1:2:5`, per bag in the body generator's model card).
    smoothing_min_cutoff_hz: 1.0
    smoothing_beta: 2.0
    smoothing_derivative_cutoff_hz: 5.0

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

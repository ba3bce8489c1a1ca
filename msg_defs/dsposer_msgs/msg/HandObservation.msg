# One hand as the headset saw it (or did not) in one frame.
# Positions are metres in the frame_id of the enclosing message's header (REP 103: x forward, z up).

uint8 SOURCE_UNKNOWN=0
# Hand keypoints detected in the egocentric camera image and lifted to 3D.
uint8 SOURCE_EGOCENTRIC_VIDEO=1
# Hand poses reported by the headset's own hand tracking (Quest / Vision Pro style).
uint8 SOURCE_DEVICE_TRACKING=2
# Ground-truth hand gated by a simulated field of view (replayed mocap / AMASS / Ego-Exo4D).
uint8 SOURCE_SIMULATED_FOV=3
# Ground truth from a recording, visible in every frame (evaluation only).
uint8 SOURCE_GROUND_TRUTH=4

# True when the hand was observed in this frame. When false, every field below is to be ignored
# (publishers leave them zero / identity / empty).
bool visible

# Detector or tracker confidence in [0, 1].
float32 confidence

# Which of the SOURCE_* constants produced this observation.
uint8 source

# Wrist position and orientation. The orientation is meaningful only when has_orientation is true
# (Ego-Exo4D-style observations carry the wrist position alone).
geometry_msgs/Pose wrist_pose
bool has_orientation

# Either empty or 21 hand keypoints (metres, same frame), in the MediaPipe / OpenPose order:
# wrist, thumb 1-4, index 1-4, middle 1-4, ring 1-4, little 1-4.
geometry_msgs/Point[] keypoints

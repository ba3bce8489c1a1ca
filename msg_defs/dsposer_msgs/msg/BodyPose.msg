# A full-body pose for one frame, as generated from the head signal and the imputed hands.

# stamp: the frame's time. frame_id: world frame of every joint pose.
std_msgs/Header header

# Identifier of the tracked body (REP 155 style: TF frames are published as <joint>_<body_id>).
string body_id

# Name of the joint set, e.g. "dsposer22" (the project's canonical 22-joint skeleton).
string skeleton

# One entry per joint, in the same order in every array below.
string[] joint_names

# Global pose of each joint in header.frame_id (metres; orientation of the joint's frame).
geometry_msgs/Pose[] poses

# Per-joint spread of the generated position (metres, root-mean-square distance of the samples from
# the mean). Empty when the producer has no spread to report (e.g. ground truth).
float32[] position_std

# How many generator samples the pose and spread come from (0 for ground truth).
uint32 num_samples

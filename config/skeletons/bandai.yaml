# Joint mapping of the Bandai-Namco Research motion datasets 1 and 2 (BVH, 30 fps) onto the
# canonical dsposer22 skeleton (dsposer_ros/skeleton.py). Another rig maps with another file like
# this one; no code change. Read by dsposer_ros.data.mapping.load_mapping.
name: bandai-namco
format: bvh

# Source length unit -> metres (the files are in centimetres).
unit_scale: 0.01
# Source world axes, found on the data: y is up (head above hips), actors walking forward move
# along +z; right-handed, so +x is the actor's left. Converted once to REP 103 (x fwd, y left, z up).
up_axis: "+y"
forward_axis: "+z"
# Position channels on every joint replace the OFFSET (MotionBuilder-style export).
position_channels: replace

# source joint -> canonical joint. Source joints not listed (joint_Root: the floor projection of the
# hips) are read for the kinematics and dropped.
joints:
  Hips: pelvis
  Spine: spine
  Chest: chest
  Neck: neck
  Head: head
  Shoulder_L: left_collar
  UpperArm_L: left_shoulder
  LowerArm_L: left_elbow
  Hand_L: left_wrist
  Shoulder_R: right_collar
  UpperArm_R: right_shoulder
  LowerArm_R: right_elbow
  Hand_R: right_wrist
  UpperLeg_L: left_hip
  LowerLeg_L: left_knee
  Foot_L: left_ankle
  Toes_L: left_foot
  UpperLeg_R: right_hip
  LowerLeg_R: right_knee
  Foot_R: right_ankle
  Toes_R: right_foot

# Canonical joints the rig lacks, placed on the segment between two source joints (t = 0 at the
# first) with the rotation of a source joint. Bandai has no third spine joint: SMPL's spine3 sits
# about a fifth of the way from spine2 (chest) to the neck.
derived:
  upper_chest: {between: [Chest, Neck], t: 0.2, rotation: Chest}

# The tracked joints (must agree with `joints`).
head: Head
left_wrist: Hand_L
right_wrist: Hand_R

# Optional bone-length normalisation: source joint -> length in metres of the bone from its parent.
# Empty: keep the recorded lengths.
bone_lengths_m: {}

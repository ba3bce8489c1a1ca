# Joint mapping of CMU-style BVH (the 31-joint rig of the CMU Graphics Lab motion capture database's
# BVH conversions, usually 120 fps) onto the canonical dsposer22 skeleton (dsposer_ros/skeleton.py).
# Read by dsposer_ros.data.mapping.load_mapping; `dsposer convert bvh TAKE.bvh --mapping cmu`.

name: cmu
format: bvh

# Source length unit -> metres. CMU's skeleton unit is 1/0.45 inch (0.0254 / 0.45 m); an export in
# another unit needs its own value (the converter refuses a take whose standing head is not
# 1.0-2.2 m above the feet and names the unit_scale that fits).
unit_scale: 0.0564444
# y up, right-handed; +z is taken as forward (the actor's left is +x).
up_axis: "+y"
forward_axis: "+z"
# Only the root has position channels.
position_channels: replace

# source joint -> canonical joint. Dropped: LHipJoint / RHipJoint (at the pelvis), LowerBack (at the
# pelvis), Neck1 (mid-neck), the finger and thumb joints.
joints:
  Hips: pelvis
  Spine: spine
  Spine1: chest
  Neck: neck
  Head: head
  LeftShoulder: left_collar
  LeftArm: left_shoulder
  LeftForeArm: left_elbow
  LeftHand: left_wrist
  RightShoulder: right_collar
  RightArm: right_shoulder
  RightForeArm: right_elbow
  RightHand: right_wrist
  LeftUpLeg: left_hip
  LeftLeg: left_knee
  LeftFoot: left_ankle
  LeftToeBase: left_foot
  RightUpLeg: right_hip
  RightLeg: right_knee
  RightFoot: right_ankle
  RightToeBase: right_foot

# The rig has two spine joints below the neck where SMPL has three: upper_chest sits between Spine1
# and the neck's base, with Spine1's rotation.
derived:
  upper_chest: {between: [Spine1, Neck], t: 0.3, rotation: Spine1}

head: Head
left_wrist: LeftHand
right_wrist: RightHand

bone_lengths_m: {}

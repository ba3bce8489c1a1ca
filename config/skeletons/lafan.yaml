# Joint mapping of LAFAN-style BVH (the 22-joint rig of Ubisoft La Forge's LAFAN1 animation
# dataset, 30 fps, centimetres) onto the canonical dsposer22 skeleton (dsposer_ros/skeleton.py).
# Read by dsposer_ros.data.mapping.load_mapping; `dsposer convert bvh TAKE.bvh --mapping lafan`.

name: lafan
format: bvh

# Source length unit -> metres (centimetres).
unit_scale: 0.01
# y up, right-handed; +z is taken as forward (the actor's left is +x).
up_axis: "+y"
forward_axis: "+z"
position_channels: replace

# source joint -> canonical joint: one to one, three spine joints like SMPL.
joints:
  Hips: pelvis
  Spine: spine
  Spine1: chest
  Spine2: upper_chest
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
  LeftToe: left_foot
  RightUpLeg: right_hip
  RightLeg: right_knee
  RightFoot: right_ankle
  RightToe: right_foot

derived: {}

head: Head
left_wrist: LeftHand
right_wrist: RightHand

bone_lengths_m: {}

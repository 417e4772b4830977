# Unitree R1 — built-in embodiment spec (see README.md for source, licence and method).
# Derived with MuJoCo FK on the description (free root, zero pose unless stated); robot faces +x, left is +y, z up.
name: unitree_r1
display_name: Unitree R1
version: '1'
source:
  git: https://github.com/unitreerobotics/unitree_ros
  commit: d6f13aad60320ce1d60a07b82a76b5a553f2a0a9
  path: robots/r1_description/R1.urdf
  mirror: unitree_r1/R1.urdf
  format: urdf
# root of the kinematic tree (the free-floating body)
root_link: pelvis_link
# welded at 0 — head pitch/yaw: not locomotion; no human keypoint drives them. DoF = the remaining 24 joints.
joints:
  exclude: [head_pitch_joint, head_yaw_joint]
keypoints:
  # midpoint of the two hip keypoints (below), in the pelvis link frame
  pelvis: {link: pelvis_link, offset: [0.0325, 0.0, -0.1072]}
  # on the trunk mid-line (y = 0), 2/3 of the way from the pelvis keypoint to the midpoint of the shoulder keypoints at the nominal pose (FK), in the torso link frame
  torso: {link: waist_yaw_link, offset: [-0.0017, 0.0, 0.0713]}
  # shoulder centre: point on the shoulder roll (abduction) axis closest to the upper-arm axis (left_shoulder_yaw_joint), zero pose
  left_shoulder: {link: left_shoulder_roll_link, offset: [-0.0344, 0.0, 0.0]}
  # elbow joint centre: origin of the elbow link (on the elbow flexion axis)
  left_elbow: {link: left_elbow_link, offset: [0.0, 0.0, 0.0]}
  # wrist: origin of the wrist roll link (the only wrist joint, at the distal end of the forearm)
  left_wrist: {link: left_wrist_roll_link, offset: [0.0, 0.0, 0.0]}
  # palm centre: on the forearm axis, halfway from the wrist to the far end of the wrist-roll (hand) link's geometry (0.142 m) → 0.071 m
  left_hand: {link: left_wrist_roll_link, offset: [0.0681, -0.0182, -0.0071]}
  # shoulder centre: point on the shoulder roll (abduction) axis closest to the upper-arm axis (right_shoulder_yaw_joint), zero pose
  right_shoulder: {link: right_shoulder_roll_link, offset: [-0.0344, 0.0, 0.0]}
  # elbow joint centre: origin of the elbow link (on the elbow flexion axis)
  right_elbow: {link: right_elbow_link, offset: [0.0, 0.0, 0.0]}
  # wrist: origin of the wrist roll link (the only wrist joint, at the distal end of the forearm)
  right_wrist: {link: right_wrist_roll_link, offset: [0.0, 0.0, 0.0]}
  # palm centre: on the forearm axis, halfway from the wrist to the far end of the wrist-roll (hand) link's geometry (0.142 m) → 0.071 m
  right_hand: {link: right_wrist_roll_link, offset: [0.0681, 0.0182, -0.0071]}
  # hip centre: point on the hip pitch (flexion) axis in the leg's sagittal plane (y of the knee centre), zero pose
  left_hip: {link: left_hip_pitch_link, offset: [0.0, 0.0402, 0.0]}
  # knee joint centre: origin of the knee link (on the knee axis)
  left_knee: {link: left_knee_link, offset: [0.0, 0.0, 0.0]}
  # ankle joint centre: origin of the ankle pitch link (pitch and roll axes meet there)
  left_ankle: {link: left_ankle_pitch_link, offset: [0.0, 0.0, 0.0]}
  # toe: front-bottom-centre of the foot link's collision geometry (sole plane, ahead of the ankle)
  left_foot: {link: left_ankle_roll_link, offset: [0.1317, 0.0002, -0.0532]}
  # hip centre: point on the hip pitch (flexion) axis in the leg's sagittal plane (y of the knee centre), zero pose
  right_hip: {link: right_hip_pitch_link, offset: [0.0, -0.0402, 0.0]}
  # knee joint centre: origin of the knee link (on the knee axis)
  right_knee: {link: right_knee_link, offset: [0.0, 0.0, 0.0]}
  # ankle joint centre: origin of the ankle pitch link (pitch and roll axes meet there)
  right_ankle: {link: right_ankle_pitch_link, offset: [0.0, 0.0, 0.0]}
  # toe: front-bottom-centre of the foot link's collision geometry (sole plane, ahead of the ankle)
  right_foot: {link: right_ankle_roll_link, offset: [0.1317, -0.0002, -0.0532]}
feet:
  # sole corners (front-left, front-right, back-left, back-right) of the collision geometry's bottom, link frame
  left:
    link: left_ankle_roll_link
    contact_points:
    - [0.1317, 0.0347, -0.0532]
    - [0.1317, -0.0342, -0.0532]
    - [-0.0485, 0.0347, -0.0532]
    - [-0.0485, -0.0342, -0.0532]
  # sole corners (front-left, front-right, back-left, back-right) of the collision geometry's bottom, link frame
  right:
    link: right_ankle_roll_link
    contact_points:
    - [0.1317, 0.0342, -0.0532]
    - [0.1317, -0.0347, -0.0532]
    - [-0.0485, 0.0342, -0.0532]
    - [-0.0485, -0.0347, -0.0532]
# standing pose: knee bent 0.30 rad; hip pitch / ankle pitch (and hip roll/yaw, ankle roll where the hip pitch axis is tilted)
# solved by least squares so each sole is level and yaw-free and the ankle is under the hip; arms down along the body,
# elbows slightly bent. root_height: lowest sole contact point at z = 0 with root_quat identity (max sole residual 0.013 mm).
nominal:
  root_height: 0.7356
  root_quat: [1.0, 0.0, 0.0, 0.0]
  joints:
    left_hip_pitch_joint: -0.2377
    left_hip_roll_joint: -0.013
    left_hip_yaw_joint: -0.0992
    left_knee_joint: 0.3
    left_ankle_pitch_joint: -0.0837
    left_ankle_roll_joint: 0.0022
    right_hip_pitch_joint: -0.2377
    right_hip_roll_joint: 0.013
    right_hip_yaw_joint: 0.0992
    right_knee_joint: 0.3
    right_ankle_pitch_joint: -0.0837
    right_ankle_roll_joint: -0.0022
    left_shoulder_pitch_joint: 0.1
    left_shoulder_roll_joint: 0.1
    left_shoulder_yaw_joint: 0.6
    left_elbow_joint: 1.2
    right_shoulder_pitch_joint: 0.1
    right_shoulder_roll_joint: -0.1
    right_shoulder_yaw_joint: -0.6
    right_elbow_joint: 1.2
# link lengths ℓ^(r) (m) at the nominal pose, by FK (`br-sdk check NAME --write-scale-table`)
scale_table:
  torso: 0.2275
  left_shoulder: 0.1787
  left_elbow: 0.1944
  left_wrist: 0.1167
  left_hand: 0.0708
  right_shoulder: 0.1787
  right_elbow: 0.1944
  right_wrist: 0.1167
  right_hand: 0.0708
  left_hip: 0.1069
  left_knee: 0.2719
  left_ankle: 0.3103
  left_foot: 0.142
  right_hip: 0.1069
  right_knee: 0.2719
  right_ankle: 0.3103
  right_foot: 0.142

# Unitree G1 (29 DoF) — built-in embodiment spec (see README.md for source, licence and method).
# Derived with MuJoCo FK on the description (free root, zero pose unless stated); robot faces +x, left is +y, z up.
name: unitree_g1
display_name: Unitree G1 (29 DoF)
version: '1'
source:
  package: example-robot-data
  path: cmeel.prefix/share/example-robot-data/robots/g1_description/urdf/g1_29dof_rev_1_0.urdf
  format: urdf
# root of the kinematic tree (the free-floating body)
root_link: pelvis
# all 29 joints of the description are DoF
keypoints:
  # midpoint of the two hip keypoints (below), in the pelvis link frame
  pelvis: {link: pelvis, offset: [0.0, 0.0, -0.1027]}
  # on the trunk mid-line (y = 0), 2/3 of the way from the pelvis keypoint to the midpoint of the shoulder keypoints at the nominal pose (FK), in the torso link frame
  torso: {link: torso_link, offset: [0.003, 0.0, 0.1145]}
  # shoulder centre: point on the shoulder roll (abduction) axis closest to the upper-arm axis (left_shoulder_yaw_joint), zero pose
  left_shoulder: {link: left_shoulder_roll_link, offset: [0.0, 0.0, 0.0]}
  # elbow joint centre: origin of the elbow link (on the elbow flexion axis)
  left_elbow: {link: left_elbow_link, offset: [0.0, 0.0, 0.0]}
  # wrist centre: origin of the wrist pitch link (wrist pitch axis meets the forearm roll axis)
  left_wrist: {link: left_wrist_pitch_link, offset: [0.0, 0.0, 0.0]}
  # palm centre: on the forearm axis, halfway from the wrist to the far end of the wrist-yaw + rubber-hand geometry (0.218 m) → 0.109 m beyond the wrist
  left_hand: {link: left_rubber_hand, offset: [0.0212, -0.0015, -0.0079]}
  # shoulder centre: point on the shoulder roll (abduction) axis closest to the upper-arm axis (right_shoulder_yaw_joint), zero pose
  right_shoulder: {link: right_shoulder_roll_link, offset: [0.0, 0.0, 0.0]}
  # elbow joint centre: origin of the elbow link (on the elbow flexion axis)
  right_elbow: {link: right_elbow_link, offset: [0.0, 0.0, 0.0]}
  # wrist centre: origin of the wrist pitch link (wrist pitch axis meets the forearm roll axis)
  right_wrist: {link: right_wrist_pitch_link, offset: [0.0, 0.0, 0.0]}
  # palm centre: on the forearm axis, halfway from the wrist to the far end of the wrist-yaw + rubber-hand geometry (0.218 m) → 0.109 m beyond the wrist
  right_hand: {link: right_rubber_hand, offset: [0.0212, 0.0015, -0.0079]}
  # hip centre: point on the hip pitch (flexion) axis in the leg's sagittal plane (y of the knee centre), zero pose
  left_hip: {link: left_hip_pitch_link, offset: [0.0, 0.0541, 0.0]}
  # knee joint centre: origin of the knee link (on the knee axis)
  left_knee: {link: left_knee_link, offset: [0.0, 0.0, 0.0]}
  # ankle joint centre: origin of the ankle pitch link (pitch and roll axes meet there)
  left_ankle: {link: left_ankle_pitch_link, offset: [0.0, 0.0, 0.0]}
  # toe: front-bottom-centre of the foot link's collision geometry (sole plane, ahead of the ankle)
  left_foot: {link: left_ankle_roll_link, offset: [0.12, 0.0, -0.035]}
  # hip centre: point on the hip pitch (flexion) axis in the leg's sagittal plane (y of the knee centre), zero pose
  right_hip: {link: right_hip_pitch_link, offset: [0.0, -0.0541, 0.0]}
  # knee joint centre: origin of the knee link (on the knee axis)
  right_knee: {link: right_knee_link, offset: [0.0, 0.0, 0.0]}
  # ankle joint centre: origin of the ankle pitch link (pitch and roll axes meet there)
  right_ankle: {link: right_ankle_pitch_link, offset: [0.0, 0.0, 0.0]}
  # toe: front-bottom-centre of the foot link's collision geometry (sole plane, ahead of the ankle)
  right_foot: {link: right_ankle_roll_link, offset: [0.12, 0.0, -0.035]}
feet:
  # sole corners (front-left, front-right, back-left, back-right) of the collision geometry's bottom, link frame
  left:
    link: left_ankle_roll_link
    contact_points:
    - [0.12, 0.03, -0.035]
    - [0.12, -0.03, -0.035]
    - [-0.05, 0.03, -0.035]
    - [-0.05, -0.03, -0.035]
  # sole corners (front-left, front-right, back-left, back-right) of the collision geometry's bottom, link frame
  right:
    link: right_ankle_roll_link
    contact_points:
    - [0.12, 0.03, -0.035]
    - [0.12, -0.03, -0.035]
    - [-0.05, 0.03, -0.035]
    - [-0.05, -0.03, -0.035]
# standing pose: knee bent 0.30 rad; hip pitch / ankle pitch (and hip roll/yaw, ankle roll where the hip pitch axis is tilted)
# solved by least squares so each sole is level and yaw-free and the ankle is under the hip; arms down along the body,
# elbows slightly bent. root_height: lowest sole contact point at z = 0 with root_quat identity (max sole residual 0.000 mm).
nominal:
  root_height: 0.7847
  root_quat: [1.0, 0.0, 0.0, 0.0]
  joints:
    left_hip_pitch_joint: -0.1413
    left_knee_joint: 0.3
    left_ankle_pitch_joint: -0.1587
    right_hip_pitch_joint: -0.1413
    right_knee_joint: 0.3
    right_ankle_pitch_joint: -0.1587
    left_shoulder_pitch_joint: 0.1
    left_shoulder_roll_joint: 0.15
    left_elbow_joint: 1.2
    right_shoulder_pitch_joint: 0.1
    right_shoulder_roll_joint: -0.15
    right_elbow_joint: 1.2
# link lengths ℓ^(r) (m) at the nominal pose, by FK (`br-sdk check NAME --write-scale-table`)
scale_table:
  torso: 0.2612
  left_shoulder: 0.1918
  left_elbow: 0.1845
  left_wrist: 0.1384
  left_hand: 0.109
  right_shoulder: 0.1918
  right_elbow: 0.1845
  right_wrist: 0.1384
  right_hand: 0.109
  left_hip: 0.1186
  left_knee: 0.3366
  left_ankle: 0.3
  left_foot: 0.131
  right_hip: 0.1186
  right_knee: 0.3366
  right_ankle: 0.3
  right_foot: 0.131

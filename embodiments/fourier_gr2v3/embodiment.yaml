# Fourier GR2 (v3.0.1) — built-in embodiment spec (see README.md for source, licence and method).
# Derived with MuJoCo FK on the description (free root, zero pose unless stated); robot faces +x, left is +y, z up.
name: fourier_gr2v3
display_name: Fourier GR2 (v3.0.1)
version: '1'
source:
  git: https://github.com/FFTAI/Wiki-GRx-Models
  commit: 7d96c758f048fe1bf92b3258864d94771ae0c093
  path: GRX/GR2/GR2v3.0.1/urdf/GR2v3.0.1.urdf
  mirror: fourier_gr2v3/urdf/GR2v3.0.1.urdf
  format: urdf
# root of the kinematic tree (the free-floating body)
root_link: base_link
# welded at 0 — head yaw/pitch: not locomotion; no human keypoint drives them (the URDF has no hand/finger joints). DoF = the remaining 27 joints.
joints:
  exclude: [head_yaw_joint, head_pitch_joint]
keypoints:
  # midpoint of the two hip keypoints (below), in the pelvis link frame
  pelvis: {link: base_link, offset: [0.0, 0.0, -0.16]}
  # on the trunk mid-line (y = 0), 2/3 of the way from the pelvis keypoint to the midpoint of the shoulder keypoints at the nominal pose (FK), in the torso link frame
  torso: {link: torso_link, offset: [0.0, 0.0, -0.1803]}
  # shoulder centre: point on the shoulder roll (abduction) axis closest to the upper-arm axis (left_shoulder_yaw_joint), zero pose
  left_shoulder: {link: left_upper_arm_roll_link, offset: [0.0, 0.0, 0.0]}
  # elbow joint centre: origin of the elbow link (on the elbow flexion axis)
  left_elbow: {link: left_lower_arm_pitch_link, offset: [0.0, 0.0, 0.0]}
  # wrist centre: origin of the wrist pitch link (wrist pitch and roll axes meet there)
  left_wrist: {link: left_hand_pitch_link, offset: [0.0, 0.0, 0.0]}
  # no hand in GR2v3.0.1.urdf (end-effector flange only): 0.09 m beyond the wrist along the forearm axis
  left_hand: {link: left_hand_roll_link, offset: [0.0, 0.0, -0.09]}
  # shoulder centre: point on the shoulder roll (abduction) axis closest to the upper-arm axis (right_shoulder_yaw_joint), zero pose
  right_shoulder: {link: right_upper_arm_roll_link, offset: [0.0, 0.0, 0.0]}
  # elbow joint centre: origin of the elbow link (on the elbow flexion axis)
  right_elbow: {link: right_lower_arm_pitch_link, offset: [0.0, 0.0, 0.0]}
  # wrist centre: origin of the wrist pitch link (wrist pitch and roll axes meet there)
  right_wrist: {link: right_hand_pitch_link, offset: [0.0, 0.0, 0.0]}
  # no hand in GR2v3.0.1.urdf (end-effector flange only): 0.09 m beyond the wrist along the forearm axis
  right_hand: {link: right_hand_roll_link, offset: [0.0, 0.0, -0.09]}
  # hip centre: point on the hip pitch (flexion) axis in the leg's sagittal plane (y of the knee centre), zero pose
  left_hip: {link: left_thigh_pitch_link, offset: [0.0, 0.0729, 0.0]}
  # knee joint centre: origin of the knee link (on the knee axis)
  left_knee: {link: left_shank_pitch_link, offset: [0.0, 0.0, 0.0]}
  # ankle joint centre: origin of the ankle pitch link (pitch and roll axes meet there)
  left_ankle: {link: left_foot_pitch_link, offset: [0.0, 0.0, 0.0]}
  # toe: front-bottom-centre of the foot link's collision geometry (sole plane, ahead of the ankle)
  left_foot: {link: left_foot_roll_link, offset: [0.2, 0.0, -0.0579]}
  # hip centre: point on the hip pitch (flexion) axis in the leg's sagittal plane (y of the knee centre), zero pose
  right_hip: {link: right_thigh_pitch_link, offset: [0.0, -0.0729, 0.0]}
  # knee joint centre: origin of the knee link (on the knee axis)
  right_knee: {link: right_shank_pitch_link, offset: [0.0, 0.0, 0.0]}
  # ankle joint centre: origin of the ankle pitch link (pitch and roll axes meet there)
  right_ankle: {link: right_foot_pitch_link, offset: [0.0, 0.0, 0.0]}
  # toe: front-bottom-centre of the foot link's collision geometry (sole plane, ahead of the ankle)
  right_foot: {link: right_foot_roll_link, offset: [0.2, 0.0, -0.0579]}
feet:
  # sole corners (front-left, front-right, back-left, back-right) of the collision geometry's bottom, link frame
  left:
    link: left_foot_roll_link
    contact_points:
    - [0.2, 0.0356, -0.0579]
    - [0.2, -0.0356, -0.0579]
    - [-0.08, 0.0356, -0.0581]
    - [-0.08, -0.0356, -0.0581]
  # sole corners (front-left, front-right, back-left, back-right) of the collision geometry's bottom, link frame
  right:
    link: right_foot_roll_link
    contact_points:
    - [0.2, 0.0356, -0.0579]
    - [0.2, -0.0356, -0.0579]
    - [-0.08, 0.0356, -0.0581]
    - [-0.08, -0.0356, -0.0581]
# standing pose: knee bent 0.30 rad; hip pitch / ankle pitch (and hip roll/yaw, ankle roll where the hip pitch axis is tilted)
# solved by least squares so each sole is level and yaw-free and the ankle is under the hip; arms down along the body,
# elbows slightly bent. root_height: lowest sole contact point at z = 0 with root_quat identity (max sole residual 0.015 mm).
nominal:
  root_height: 0.9933
  root_quat: [1.0, 0.0, 0.0, 0.0]
  joints:
    left_shoulder_pitch_joint: 0.1
    left_shoulder_roll_joint: 0.15
    right_shoulder_pitch_joint: 0.1
    right_shoulder_roll_joint: -0.15
    left_hip_pitch_joint: -0.179
    left_hip_roll_joint: -0.0069
    left_hip_yaw_joint: -0.0891
    left_knee_pitch_joint: 0.3
    left_ankle_pitch_joint: -0.1439
    right_hip_pitch_joint: -0.179
    right_hip_roll_joint: 0.0069
    right_hip_yaw_joint: 0.0891
    right_knee_pitch_joint: 0.3
    right_ankle_pitch_joint: -0.1439
# link lengths ℓ^(r) (m) at the nominal pose, by FK (`br-sdk check NAME --write-scale-table`)
scale_table:
  torso: 0.3606
  left_shoulder: 0.2922
  left_elbow: 0.2555
  left_wrist: 0.2195
  left_hand: 0.09
  right_shoulder: 0.2922
  right_elbow: 0.2555
  right_wrist: 0.2195
  right_hand: 0.09
  left_hip: 0.14
  left_knee: 0.378
  left_ankle: 0.406
  left_foot: 0.2082
  right_hip: 0.14
  right_knee: 0.378
  right_ankle: 0.406
  right_foot: 0.2082

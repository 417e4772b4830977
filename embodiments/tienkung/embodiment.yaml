# X-Humanoid TienKung 2 Lite — built-in embodiment spec (see README.md for source, licence and method).
# Derived with MuJoCo FK on the description (free root, zero pose unless stated); robot faces +x, left is +y, z up.
name: tienkung
display_name: X-Humanoid TienKung 2 Lite
version: '1'
source:
  git: https://github.com/Open-X-Humanoid/TienKung-Lab
  commit: 7ce828b22139378d7a032ee4eeb52151bd322cf3
  path: legged_lab/assets/tienkung2_lite/urdf/tienkung2_lite.urdf
  mirror: tienkung2_lite/urdf/tienkung2_lite.urdf
  format: urdf
# root of the kinematic tree (the free-floating body)
root_link: pelvis
# all 20 joints of the description are DoF
keypoints:
  # midpoint of the two hip keypoints (below), in the pelvis link frame
  pelvis: {link: pelvis, offset: [0.0, 0.0002, -0.1317]}
  # on the trunk mid-line (y = 0), 2/3 of the way from the pelvis keypoint to the midpoint of the shoulder keypoints at the nominal pose (FK), in the torso link frame
  torso: {link: pelvis, offset: [0.0, 0.0, 0.2115]}
  # shoulder centre: point on the shoulder roll (abduction) axis closest to the upper-arm axis (shoulder_yaw_l_joint), zero pose
  left_shoulder: {link: shoulder_roll_l_link, offset: [0.0, 0.0, 0.0]}
  # elbow joint centre: origin of the elbow link (on the elbow flexion axis)
  left_elbow: {link: elbow_pitch_l_link, offset: [0.0, 0.0, 0.0]}
  # no wrist joint: distal end of the forearm, where the forearm mesh widens into its end cap (0.29 m below the elbow)
  left_wrist: {link: elbow_pitch_l_link, offset: [-0.02, 0.0, -0.29]}
  # no hand: centre of the forearm's end cap (0.33 m below the elbow; the mesh ends at 0.355 m)
  left_hand: {link: elbow_pitch_l_link, offset: [-0.02, 0.0, -0.33]}
  # shoulder centre: point on the shoulder roll (abduction) axis closest to the upper-arm axis (shoulder_yaw_r_joint), zero pose
  right_shoulder: {link: shoulder_roll_r_link, offset: [0.0, 0.0, 0.0]}
  # elbow joint centre: origin of the elbow link (on the elbow flexion axis)
  right_elbow: {link: elbow_pitch_r_link, offset: [0.0, 0.0, 0.0]}
  # no wrist joint: distal end of the forearm, where the forearm mesh widens into its end cap (0.29 m below the elbow)
  right_wrist: {link: elbow_pitch_r_link, offset: [-0.02, 0.0, -0.29]}
  # no hand: centre of the forearm's end cap (0.33 m below the elbow; the mesh ends at 0.355 m)
  right_hand: {link: elbow_pitch_r_link, offset: [-0.02, 0.0, -0.33]}
  # hip centre: point on the hip pitch (flexion) axis in the leg's sagittal plane (y of the knee centre), zero pose
  left_hip: {link: hip_pitch_l_link, offset: [0.0, 0.0, 0.0]}
  # knee joint centre: origin of the knee link (on the knee axis)
  left_knee: {link: knee_pitch_l_link, offset: [0.0, 0.0, 0.0]}
  # ankle joint centre: origin of the ankle pitch link (pitch and roll axes meet there)
  left_ankle: {link: ankle_pitch_l_link, offset: [0.0, 0.0, 0.0]}
  # toe: front-bottom-centre of the foot link's collision geometry (sole plane, ahead of the ankle)
  left_foot: {link: ankle_roll_l_link, offset: [0.15, 0.0, -0.057]}
  # hip centre: point on the hip pitch (flexion) axis in the leg's sagittal plane (y of the knee centre), zero pose
  right_hip: {link: hip_pitch_r_link, offset: [0.0, 0.0004, 0.0]}
  # knee joint centre: origin of the knee link (on the knee axis)
  right_knee: {link: knee_pitch_r_link, offset: [0.0, 0.0, 0.0]}
  # ankle joint centre: origin of the ankle pitch link (pitch and roll axes meet there)
  right_ankle: {link: ankle_pitch_r_link, offset: [0.0, 0.0, 0.0]}
  # toe: front-bottom-centre of the foot link's collision geometry (sole plane, ahead of the ankle)
  right_foot: {link: ankle_roll_r_link, offset: [0.15, 0.0, -0.057]}
feet:
  # sole corners (front-left, front-right, back-left, back-right) of the collision geometry's bottom, link frame
  left:
    link: ankle_roll_l_link
    contact_points:
    - [0.15, 0.0336, -0.057]
    - [0.15, -0.0336, -0.057]
    - [-0.08, 0.0336, -0.057]
    - [-0.08, -0.0336, -0.057]
  # sole corners (front-left, front-right, back-left, back-right) of the collision geometry's bottom, link frame
  right:
    link: ankle_roll_r_link
    contact_points:
    - [0.15, 0.0336, -0.057]
    - [0.15, -0.0336, -0.057]
    - [-0.08, 0.0336, -0.057]
    - [-0.08, -0.0336, -0.057]
# standing pose: knee bent 0.30 rad; hip pitch / ankle pitch (and hip roll/yaw, ankle roll where the hip pitch axis is tilted)
# solved by least squares so each sole is level and yaw-free and the ankle is under the hip; arms down along the body,
# elbows slightly bent. root_height: lowest sole contact point at z = 0 with root_quat identity (max sole residual 0.000 mm).
nominal:
  root_height: 0.9797
  root_quat: [1.0, 0.0, 0.0, 0.0]
  joints:
    hip_pitch_l_joint: -0.15
    knee_pitch_l_joint: 0.3
    ankle_pitch_l_joint: -0.15
    hip_pitch_r_joint: -0.15
    knee_pitch_r_joint: 0.3
    ankle_pitch_r_joint: -0.15
    shoulder_pitch_l_joint: 0.1
    shoulder_roll_l_joint: 0.15
    elbow_pitch_l_joint: -0.3
    shoulder_pitch_r_joint: 0.1
    shoulder_roll_r_joint: -0.15
    elbow_pitch_r_joint: -0.3
# link lengths ℓ^(r) (m) at the nominal pose, by FK (`br-sdk check NAME --write-scale-table`)
scale_table:
  torso: 0.3432
  left_shoulder: 0.2736
  left_elbow: 0.2807
  left_wrist: 0.2907
  left_hand: 0.04
  right_shoulder: 0.2736
  right_elbow: 0.2807
  right_wrist: 0.2907
  right_hand: 0.04
  left_hip: 0.1498
  left_knee: 0.4
  left_ankle: 0.4
  left_foot: 0.1605
  right_hip: 0.1498
  right_knee: 0.4
  right_ankle: 0.4
  right_foot: 0.1605

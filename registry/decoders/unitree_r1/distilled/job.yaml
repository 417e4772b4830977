kind: distill
robot: unitree_r1
seed: 0
out: ../../../../runs/distill_unitree_r1
init: null
corrections: 1
correction_gradient: true
canonical_body: true
device: auto
model:
  hidden: 96
  head_hidden: 96
  dilations:
  - 1
  - 2
  - 4
  kernel: 3
  causal: false
  visual_features: 0
data:
  generated_minutes: 30.0
  generated_seed: 0
  robot_space_minutes: 40.0
  robot_space_spread: 0.9
  robot_space_key_s:
  - 0.25
  - 0.8
  robot_space_tilt_deg: 20.0
  paths: []
  proportion_copies: 1
  proportion_sigma: 0.12
  direction_sigma_deg: 0.0
  trunk_fraction_range: null
  shoulder_elevation_deg: 0.0
  distal_sigma_deg: 20.0
  ik_labels: false
  teacher: unitree_r1
  targets: conformed
  heldout_minutes: 3.0
  heldout_seed: 1000
train:
  steps: 16000
  batch: 80
  window: 16
  lr: 0.002
  warmup: 200
  weight_decay: 0.0
  checkpoint_every: 250
  threads: 1
  time_limit_min: 18.0
losses:
  geo: 1.0
  dir: 0.1
  trans: 0.5
  ori: 0.05
  temp: 0.5
  lim: 10.0
  world: 0.5
  label: 1.0
keypoint_weights:
  left_hand: 2.0
  right_hand: 2.0
  left_foot: 2.0
  right_foot: 2.0
  left_wrist: 1.5
  right_wrist: 1.5
  left_ankle: 1.5
  right_ankle: 1.5

kind: adapt
robot: atlas
seed: 0
out: /work/main/runs/adapt_atlas
init: null
model:
  hidden: 256
  head_hidden: 256
  dilations:
  - 1
  - 2
  - 4
  kernel: 3
  causal: false
  visual_features: 0
data:
  generated_minutes: 20.0
  generated_seed: 0
  robot_space_minutes: 5.0
  paths: []
  proportion_copies: 1
  proportion_sigma: 0.12
  heldout_minutes: 3.0
  heldout_seed: 1000
train:
  steps: 2500
  batch: 48
  window: 40
  lr: 0.002
  warmup: 50
  weight_decay: 0.0
  checkpoint_every: 250
  threads: 1
  time_limit_min: 12.0
losses:
  geo: 1.0
  dir: 0.1
  trans: 0.5
  ori: 0.05
  temp: 0.5
  lim: 10.0
  world: 0.5
keypoint_weights:
  left_hand: 2.0
  right_hand: 2.0
  left_foot: 2.0
  right_foot: 2.0
  left_wrist: 1.5
  right_wrist: 1.5
  left_ankle: 1.5
  right_ankle: 1.5

# Adaptation job: only the robot's root-orientation and DoF branches and its nominal state μ_r train; the shared
# model is frozen. `robot` and `out` are filled in by `br-sdk adapt NAME` when omitted.
#   br-sdk adapt NAME [--job templates/jobs/adapt.yaml] [--resume] [--publish]
kind: adapt
robot: unitree_h1
seed: 0
out: ../../runs/adapt_unitree_h1
init: null                   # the shared model; null = the shipped registry/decoders/shared/shared.safetensors
data:
  generated_minutes: 20
  generated_seed: 0
  robot_space_minutes: 5
  paths: []
  proportion_copies: 1
  proportion_sigma: 0.12
  heldout_minutes: 3
  heldout_seed: 1000
train: {steps: 2500, batch: 48, window: 40, lr: 0.002, warmup: 50, checkpoint_every: 250, threads: 1, time_limit_min: 12}
losses: {geo: 1.0, dir: 0.1, trans: 0.5, ori: 0.05, temp: 0.5, lim: 10.0, world: 0.5}

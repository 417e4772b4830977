# Pretraining job: the shared model (encoder, temporal module, trunk, root-translation branch) and the
# unitree_g1 head, on built-in generated human motion plus label-free robot-space trajectories.
#   br-sdk pretrain --job templates/jobs/pretrain.yaml [--resume] [--publish]
kind: pretrain
robot: unitree_g1
seed: 0
out: ../../runs/pretrain_unitree_g1     # relative to this file
model: {hidden: 256, head_hidden: 256, dilations: [1, 2, 4], kernel: 3, causal: false}
data:
  generated_minutes: 40      # built-in generator, seed below (no downloads)
  generated_seed: 0
  robot_space_minutes: 10    # smooth random in-limit G1 trajectories, FK keypoints as input
  paths: []                  # add your own .bvh / .npz files or folders here
  proportion_copies: 1       # + every clip again, performed by a body of random link proportions
  proportion_sigma: 0.12
  heldout_minutes: 3
  heldout_seed: 1000
train: {steps: 2500, batch: 40, window: 40, lr: 0.001, warmup: 100, checkpoint_every: 100, threads: 1, time_limit_min: 50}
losses: {geo: 1.0, dir: 0.1, trans: 0.5, ori: 0.05, temp: 0.5, lim: 10.0, world: 0.5}

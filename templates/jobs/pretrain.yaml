# Pretraining job: the shared model (encoder, temporal module, trunk, root-translation branch) and the
# unitree_g1 head, on built-in generated human motion plus robot-space trajectories of G1 (its own FK keypoints
# as the input; their joint angles as labels).
#   br-sdk pretrain --job templates/jobs/pretrain.yaml [--resume] [--publish]
kind: pretrain
robot: unitree_g1
seed: 0
out: ../../runs/pretrain_unitree_g1     # relative to this file
model: {hidden: 256, head_hidden: 256, dilations: [1, 2, 4], kernel: 3, causal: false}
data:
  generated_minutes: 40      # built-in generator, seed below (no downloads)
  generated_seed: 0
  robot_space_minutes: 80    # smooth random in-limit G1 trajectories
  robot_space_spread: 0.9    # joints within nominal ± 0.9 · (limit − nominal)
  robot_space_key_s: [0.25, 0.8]
  robot_space_tilt_deg: 20
  paths: []                  # add your own .bvh / .npz files or folders here
  proportion_copies: 1       # + every clip again, performed by a body of random link proportions
  proportion_sigma: 0.12
  heldout_minutes: 3
  heldout_seed: 1000
train: {steps: 13000, batch: 80, window: 16, lr: 0.001, warmup: 200, checkpoint_every: 250, threads: 2,
        time_limit_min: 120}
losses: {geo: 1.0, dir: 0.1, trans: 0.5, ori: 0.05, temp: 0.5, lim: 10.0, world: 0.5, label: 1.0}

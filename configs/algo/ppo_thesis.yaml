# @package _global_
# Seed 001's Table 5.1: gamma 0.99, lr 3e-4, clip 0.2, GAE lambda 0.95, target KL 0.01, 2048 steps per
# batch (16 envs x 16-step unrolls x 8), 200-step episodes, 10 epochs per batch, 10M steps.
# Global package: it also sets the env's episode length; command-line overrides still win.
algo:
  name: ppo
  total_timesteps: 10000000
  num_envs: 16
  unroll_length: 16
  num_unrolls: 8
  num_minibatches: 32
  update_epochs: 10
  learning_rate: 0.0003
  anneal_lr: false
  gamma: 0.99
  gae_lambda: 0.95
  clip_eps: 0.2
  clip_value: false
  vf_coef: 0.5
  ent_coef: 0.0
  max_grad_norm: 0.5
  normalize_observations: true
  reward_scaling: 1.0
  normalize_advantages: true
  target_kl: 0.01
  distribution: normal
  num_seeds: 1
  num_evals: 20
  eval_envs: 16
  remat: false
  unroll_bptt: true  # 16-step replays unrolled: 1.12x faster updates, +15 s compile (2-core CPU, legged6)
env:
  episode_length: 200

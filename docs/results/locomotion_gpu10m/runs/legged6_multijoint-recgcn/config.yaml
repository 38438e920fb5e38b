env:
  name: legged6_multijoint
policy:
  name: recgcn
algo:
  name: ppo
  total_timesteps: 10000000
  num_envs: 1024
  unroll_length: 5
  num_unrolls: 16
  num_minibatches: 32
  update_epochs: 4
  learning_rate: 0.0003
  anneal_lr: false
  gamma: 0.97
  gae_lambda: 0.95
  clip_eps: 0.3
  clip_value: false
  vf_coef: 0.5
  ent_coef: 0.01
  max_grad_norm: 1.0
  normalize_observations: true
  reward_scaling: 10.0
  normalize_advantages: true
  target_kl: 0.0
  distribution: tanh_normal
  num_seeds: 5
  num_evals: 10
  eval_envs: 128
  remat: false
  unroll_bptt: true
seed: 0
resume: null
run_dir: null

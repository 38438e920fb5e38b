env:
  name: legged6
  num_legs: 6
  joints_per_leg: 2
  torso_joints: false
  torso_contacts: false
  gear: 30.0
  timestep: 0.01
  frame_skip: 5
  solver_iterations: 1
  ls_iterations: 4
  episode_length: 1000
  forward_reward_weight: 1.0
  ctrl_cost_weight: 4.0
  contact_cost_weight: 0.0005
  contact_force_max: 1.0
  healthy_reward: 1.0
  healthy_z_range:
  - 0.2
  - 1.0
  reset_noise_scale: 0.1
  randomize_mass: 0.0
  randomize_friction: 0.0
policy:
  name: mlp
  hidden_sizes:
  - 64
  - 64
  activation: tanh
  log_std_init: -0.5
algo:
  name: ppo
  total_timesteps: 2000000
  num_envs: 128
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
  num_seeds: 1
  num_evals: 10
  eval_envs: 16
seed: 0
resume: null
run_dir: /tmp/cpurun/l6mlp
distributed:
  enabled: false
  coordinator_address: null
  num_processes: null
  process_id: null

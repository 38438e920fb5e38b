# @package _global_
# Seed 001's 10-legged creature, on MJX. Any even leg count: env.num_legs=N.
# _self_ first: an algorithm preset may adjust env settings (ppo_thesis sets episode_length).
defaults:
  - _self_
  - /policy: recgcn
  - /algo: ppo

env:
  name: legged10
  num_legs: 10
  joints_per_leg: 2
  torso_joints: false
  torso_contacts: false
  gear: 30.0
  timestep: 0.01
  frame_skip: 5
  solver_iterations: 1
  ls_iterations: 4
  jacobian: auto
  episode_length: 1000
  forward_reward_weight: 1.0
  ctrl_cost_weight: 4.0
  contact_cost_weight: 0.0005
  contact_force_max: 1.0
  healthy_reward: 1.0
  healthy_z_range: [0.2, 1.0]
  reset_noise_scale: 0.1
  randomize_mass: 0.0
  randomize_friction: 0.0

# @package _global_
# Brax's ant (mjx backend) behind our env interface: the baseline of the PPO benchmark.
defaults:
  - _self_
  - /policy: mlp
  - /algo: ppo

env:
  name: ant
  backend: mjx
  episode_length: 1000

# @package _global_
# The swarm of seed 000. Its expert makes imitation the default algorithm.
# _self_ first: an algorithm preset may adjust env settings (ppo_thesis sets episode_length).
defaults:
  - _self_
  - /policy: consensus
  - /algo: imitation

env:
  name: consensus
  num_robots: 6
  topology: [complete, cycle, line, random]
  gain: 1.0
  dt: 0.01
  episode_length: 500
  max_speed: 0.0
  init_radius: 1.0
  edge_prob: 0.3
  comm_radius: 1.0
  weighted: false
  weight_range: [0.5, 1.5]
  consensus_eps: 0.01
  control_cost: 0.01

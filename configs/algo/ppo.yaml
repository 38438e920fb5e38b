# Massively parallel PPO in the style of Brax's ant settings: 4096 envs, short unrolls, many minibatches.
# Each update collects num_envs * unroll_length * num_unrolls = 327,680 steps.
name: ppo
total_timesteps: 10000000   # seed 001's budget
num_envs: 4096
unroll_length: 5            # truncated-BPTT length of recurrent policies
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
target_kl: 0.0              # 0 = no early stop
distribution: tanh_normal
num_seeds: 1
num_evals: 10
eval_envs: 128
# Recurrent policies: recompute each BPTT step in the backward pass instead of storing its activations;
# unroll the replay's steps in the compiled program instead of looping (no loop-carried stored activations;
# 1.45x faster recgcn updates on an H200, docs/benchmarks.md). Neither changes the gradients.
remat: false
unroll_bptt: true

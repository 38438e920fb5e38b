# Behavioural cloning / DAgger from the env's expert (seed 000).
name: imitation
mode: dagger            # dagger | bc
num_envs: 64
rollout_length: 50      # env steps per env per iteration
num_iterations: 100
sgd_steps: 20           # gradient steps per iteration
batch_size: 256         # transitions per gradient step
buffer_size: 50000      # transitions kept on device (oldest overwritten)
learning_rate: 0.001
max_grad_norm: 1.0
beta_start: 1.0         # DAgger: probability of executing the expert's action at iteration 0
beta_decay: 0.9         # multiplied in every iteration
beta_min: 0.0
iterations_per_chunk: 10
eval_topologies: [complete, cycle, line, random, weak, disk]
eval_sizes: [6, 20, 100]
eval_envs: 16
eval_steps: 1000

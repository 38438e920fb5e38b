# Stacked Kipf & Welling graph convolutions with residual connections.
name: gcn
hidden_size: 64
num_layers: 2
activation: relu
# dense [N, N] propagation or segment sums (jraph-style): dense ran 1.21x-1.58x faster on an H100
# for 18-legged graphs at 4096-65536 envs (docs/benchmarks.md, session 9).
backend: dense
log_std_init: -0.5
separate_critic: true
# Matmul precision of the policy and its gradients: float32 (the GPUs' own default, TF32, has
# silently hurt RL). On GPUs: bf16_3x (tensor cores, far more accurate than TF32), bf16_6x (nearly
# float32), bf16, tf32; CPUs run them all in float32.
precision: float32

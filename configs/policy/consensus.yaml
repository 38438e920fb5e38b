# Seed 000's decoupled consensus network (swarm only).
name: consensus
hidden_sizes: [32, 32]
activation: relu
normalization: sum
log_std_init: -0.5
# Matmul precision of the policy and its gradients: float32 (the GPUs' own default, TF32, has
# silently hurt RL). On GPUs: bf16_3x (tensor cores, far more accurate than TF32), bf16_6x (nearly
# float32), bf16, tf32; CPUs run them all in float32.
precision: float32

# Seed 001's FNN baseline on the flat observation: separate actor and critic towers.
name: mlp
hidden_sizes: [64, 64]
activation: tanh
log_std_init: -0.5
# Matmul precision of the policy and its gradients: float32 (the GPUs' own default, TF32, has
# silently hurt RL). On GPUs: bf16_3x (tensor cores, far more accurate than TF32), bf16_6x (nearly
# float32), bf16, tf32; CPUs run them all in float32.
precision: float32

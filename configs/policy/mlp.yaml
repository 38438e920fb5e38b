# Seed 001's FNN baseline on the flat observation: separate actor and critic towers.
name: mlp
hidden_sizes: [64, 64]
activation: tanh
log_std_init: -0.5
# Matmul precision of the policy (and its gradients): float32 (default; the GPU default TF32 has
# silently hurt RL), bf16_3x / bf16_6x (tensor cores, ~float32 accuracy), bf16, tf32 (GPU only).
precision: float32

# Seed 000's decoupled consensus network (swarm only).
name: consensus
hidden_sizes: [32, 32]
activation: relu
normalization: sum
log_std_init: -0.5
# Matmul precision of the policy (and its gradients): float32 (default; the GPU default TF32 has
# silently hurt RL), bf16_3x / bf16_6x (tensor cores, ~float32 accuracy), bf16, tf32 (GPU only).
precision: float32

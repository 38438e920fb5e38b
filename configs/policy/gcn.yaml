# Stacked Kipf & Welling graph convolutions with residual connections.
name: gcn
hidden_size: 64
num_layers: 2
activation: relu
backend: dense
log_std_init: -0.5
separate_critic: true
# Matmul precision of the policy (and its gradients): float32 (default; the GPU default TF32 has
# silently hurt RL), bf16_3x / bf16_6x (tensor cores, ~float32 accuracy), bf16, tf32 (GPU only).
precision: float32

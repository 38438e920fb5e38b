# Stacked Kipf & Welling graph convolutions with residual connections.
name: gcn
hidden_size: 64
num_layers: 2
activation: relu
backend: dense
log_std_init: -0.5
separate_critic: true

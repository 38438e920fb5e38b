# Seed 001's FNN baseline on the flat observation: separate actor and critic towers.
name: mlp
hidden_sizes: [64, 64]
activation: tanh
log_std_init: -0.5

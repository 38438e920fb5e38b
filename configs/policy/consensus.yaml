# Seed 000's decoupled consensus network (swarm only).
name: consensus
hidden_sizes: [32, 32]
activation: relu
normalization: sum
log_std_init: -0.5

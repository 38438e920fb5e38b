# PyTorch Geometric Temporal's GConvGRU (seed 001's RecGCN) with per-node action and pooled value heads.
name: recgcn
hidden_size: 64
# Chebyshev filter size K (gates see K - 1 hops). K = 6 is seed 001's setting for the 18-legged
# creature, the only value the seed reports (its table leaves K blank for 6 and 10 legs); smaller
# creatures may set e.g. policy.k=2, which costs about a third of the propagations.
k: 6
num_layers: 1
# 0: the first cell reads raw node features (PyG-Temporal weights with in_channels = F fit it).
encoder_size: 0
head_sizes: [64]
activation: tanh
# dense [N, N] propagation or segment sums (jraph-style): dense ran 1.37x-1.94x faster on an H100
# for 18-legged graphs at 4096-65536 envs (docs/benchmarks.md, session 18).
backend: dense
log_std_init: -0.5
separate_critic: true
# Matmul precision of the policy and its gradients: float32 (the GPUs' own default, TF32, has
# silently hurt RL). On GPUs: bf16_3x (tensor cores, far more accurate than TF32), bf16_6x (nearly
# float32), bf16, tf32; CPUs run them all in float32.
precision: float32

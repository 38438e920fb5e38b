# Top-level config. The env's own file picks its default policy and algorithm;
# `policy=...` and `algo=...` on the command line override them.
defaults:
  - env: consensus
  - _self_
  - override hydra/job_logging: disabled
  - override hydra/hydra_logging: disabled

seed: 0
# A run dir to continue from its latest checkpoint (PPO).
resume: null
# Where the run writes config.yaml, metrics.csv, checkpoints and figures;
# null = runs/<env>-<policy>-<algo>-<date>-<time>.
run_dir: null

# XLA's persistent compilation cache: a rerun with the same shapes (another seed, a resume, the
# same study) loads its compiled programs instead of compiling them again. null turns it off.
compile_cache: "${oc.env:JAX_COMPILATION_CACHE_DIR,'~/.cache/mjx_graphrl/jax'}"

# Multi-host PPO (jax.distributed): start train.py once per host with the same overrides plus
# distributed.enabled=true and a run_dir all hosts share; the env batch is sharded over every
# device of every host. Leave the three below null where JAX detects the cluster (SLURM, Open MPI,
# Kubernetes), else give process 0's host:port, the number of processes and each one's rank.
distributed:
  enabled: false
  coordinator_address: null
  num_processes: null
  process_id: null

# train.py makes its own run directory: Hydra writes nothing and does not chdir.
hydra:
  run:
    dir: .
  sweep:  # -m: Hydra's multirun.yaml (the sweep's overrides) goes beside the runs; each job's run_dir is its own
    dir: runs/multirun-${now:%Y%m%d-%H%M%S}
    subdir: .
  output_subdir: null
  job:
    chdir: false

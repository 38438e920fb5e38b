"""Reproductions of the seeds' experiments: `python -m mjx_graphrl.studies <name> [--scale small|full]`.

  locomotion  seed 001: GCN vs RecGCN, FNN vs RecGCN on legged6/10/18 and legged6_multijoint (PPO)
  transfer    NerveNet-style zero-shot size transfer of GCN/RecGCN vs training on the target from scratch
  consensus   seed 000: expert vs learned controllers, generalization to N and graphs, BC vs DAgger vs PPO

Each writes figures (PNG), a markdown table `<name>.md` and the raw numbers `results.json` under
`<out>/<name>/`; PPO runs keep their run directories (renderable with `python -m mjx_graphrl.render`)
under `<out>/<name>/runs/`. `small` finishes in 1-3 minutes on a CPU (too little to learn; it checks
the pipeline); `full` is the issue's budget (>= 5 seeds, 10M env steps), meant for a GPU.
`--seeds`, `--timesteps` and `--ppo-set KEY=VALUE ...` change a scale's budget and PPO settings;
`--experiments fig5_1,...` runs some of the locomotion figures; `--policies gcn` and `--transfers
legged6:legged18,...` some of the transfer study's policies and (source, target) pairs.
"""

from __future__ import annotations

# name -> module with `run(out_dir, scale, **overrides) -> dict`.
STUDIES = {
  "locomotion": "mjx_graphrl.studies.locomotion",
  "transfer": "mjx_graphrl.studies.transfer",
  "consensus": "mjx_graphrl.studies.consensus",
}
SCALES = ("small", "full")

"""What the studies share: confidence intervals over seeds, PPO runs kept as run directories, their
evaluation curves, return-curve figures and markdown tables."""

from __future__ import annotations

import dataclasses
import itertools
import json
import math
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from mjx_graphrl import checkpoint
from mjx_graphrl.logger import evaluation_rows

LEVEL = 0.95


def mean_ci(values, axis: int = -1, level: float = LEVEL) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
  """Mean over seeds and its two-sided Student-t confidence interval (seeds [..., S] along `axis`):
  mean +- t_{(1 + level) / 2, S - 1} * sd / sqrt(S). NaN seeds are left out; fewer than 2 seeds give
  a NaN interval. Returns (mean, low, high), each with `axis` removed."""
  from scipy import stats

  x = np.asarray(values, np.float64)
  n = np.sum(np.isfinite(x), axis=axis)
  with np.errstate(invalid="ignore", divide="ignore"), warnings.catch_warnings():
    warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN seeds: a NaN mean is the answer
    finite = np.where(np.isfinite(x), x, np.nan)  # +-inf seeds are left out like NaN ones, in both
    mean = np.nanmean(finite, axis=axis) if x.size else np.nan
    sd = np.nanstd(finite, axis=axis, ddof=1) if np.max(n, initial=0) > 1 else np.full_like(mean, np.nan)
    half = stats.t.ppf(0.5 + level / 2, np.maximum(n - 1, 1)) * sd / np.sqrt(np.maximum(n, 1))
  half = np.where(n > 1, half, np.nan)
  return mean, mean - half, mean + half


def ratio_ci(numerator, denominator, level: float = LEVEL):
  """Fieller's interval of mean(numerator) / mean(denominator), seeds [S] of each apart (they are
  different runs): the ratios r with |mean(num) - r mean(den)| <= t * se(mean(num) - r mean(den)),
  t from Student's t with Welch-Satterthwaite's degrees of freedom at the point ratio. At 3-5 seeds it
  covers about `level` (simulated: 95-97% at 95%), where the percentile bootstrap used before covered
  79-88%. Where the denominator's mean is <= 0, or not significantly above 0 (then the interval is
  unbounded), returns NaN; NaN too with fewer than 2 finite seeds on either side. Returns (low, high)."""
  from scipy import stats

  num, den = (np.asarray(v, np.float64) for v in (numerator, denominator))
  num, den = num[np.isfinite(num)], den[np.isfinite(den)]
  if len(num) < 2 or len(den) < 2:
    return math.nan, math.nan
  a, b = num.mean(), den.mean()
  va, vb = num.var(ddof=1) / len(num), den.var(ddof=1) / len(den)  # squared standard errors of the means
  if b <= 0:
    return math.nan, math.nan
  w_num, w_den = va, (a / b) ** 2 * vb  # the two variances of mean(num) - r mean(den) at r = a / b
  if w_num + w_den > 0:
    df = (w_num + w_den) ** 2 / (w_num ** 2 / (len(num) - 1) + w_den ** 2 / (len(den) - 1))
  else:  # no spread on either side: the interval is the point
    df = min(len(num), len(den)) - 1
  t = stats.t.ppf(0.5 + level / 2, df)
  quad = b * b - t * t * vb  # > 0: the denominator is significantly positive, the interval bounded
  if quad <= 0:
    return math.nan, math.nan
  half = math.sqrt(t * t * (a * a * vb + va * quad))
  return float((a * b - half) / quad), float((a * b + half) / quad)


def format_number(x: float, digits: int = 3) -> str:
  """`digits` significant figures ('12.3', '0.0521'), but whole units with thousands separators from
  100 on ('1,122', not '1.12e+03'): returns of a thousand and more stay readable and exact to the unit."""
  return f"{x:,.0f}" if abs(x) >= 100 else f"{x:.{digits}g}"


def format_ci(mean: float, low: float, high: float, digits: int = 3) -> str:
  """'12.3 [10.1, 14.5]', '1,000 [879, 1,122]'; '-' for a NaN mean; no interval where it is NaN (one seed)."""
  if not np.isfinite(mean):
    return "-"
  if not (np.isfinite(low) and np.isfinite(high)):
    return format_number(mean, digits)
  return f"{format_number(mean, digits)} [{format_number(low, digits)}, {format_number(high, digits)}]"


def markdown_table(header: list[str], rows: list[list[Any]]) -> str:
  lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
  lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
  return "\n".join(lines)


def _plain(value):
  """Config values as YAML/JSON writes them (tuples -> lists)."""
  if isinstance(value, (tuple, list)):
    return [_plain(v) for v in value]
  if isinstance(value, dict):
    return {k: _plain(v) for k, v in value.items()}
  return value


def overrides_note(seeds=None, timesteps=None, ppo_set=None, seed: int = 0, **named) -> list[str]:
  """Markdown lines naming the command-line flags that changed the scale's settings ([] if none), so
  that a report of a smaller (or other) study never reads as the scale's own. `named`: other flags,
  e.g. policies=("gcn",) or transfers=(("legged6", "legged18"),)."""
  flags = [f"--seeds {seeds}"] if seeds is not None else []
  flags += [f"--seed {seed}"] if seed else []
  flags += [f"--timesteps {timesteps}"] if timesteps is not None else []
  flags += ["--ppo-set " + " ".join(f"{k}={v}" for k, v in ppo_set.items())] if ppo_set else []
  for name, value in named.items():
    if value is not None:
      items = (":".join(v) if isinstance(v, tuple) else str(v) for v in value)
      flags.append(f"--{name} {','.join(items)}")
  return [f"Not the scale's own settings: run with `{' '.join(flags)}`.", ""] if flags else []


def write_report(out: Path, name: str, md: list[str], results: dict) -> None:
  """A study's outputs: <out>/<name>.md from the markdown lines, <out>/results.json, and the
  markdown echoed to the terminal."""
  text = "\n".join(md)
  (Path(out) / f"{name}.md").write_text(text + "\n")
  write_json(Path(out) / "results.json", results)
  print(text)


def write_json(path: str | Path, data: Any) -> None:
  def default(o):
    if isinstance(o, np.generic):
      return o.item()
    if isinstance(o, np.ndarray):
      return o.tolist()
    return str(o)

  def clean(o):  # NaN is not JSON: null
    if isinstance(o, float) and not math.isfinite(o):
      return None
    if isinstance(o, dict):
      return {str(k): clean(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
      return [clean(v) for v in o]
    if isinstance(o, (np.ndarray, np.generic)):
      return clean(np.asarray(o).tolist())
    return o

  Path(path).write_text(json.dumps(clean(data), indent=1, default=default) + "\n")


# -- PPO runs ------------------------------------------------------------------------------------------

@dataclasses.dataclass(frozen=True)
class PPORun:
  """One vmapped-over-seeds PPO run of a study; `run_dir` is a train.py-style run directory."""

  env: str
  policy: str
  env_overrides: dict
  policy_overrides: dict
  run_dir: Path

  @property
  def label(self) -> str:
    return f"{self.env} {self.policy}"


def override_ppo(algo, seeds: int | None = None, timesteps: int | None = None, ppo_set: dict | None = None):
  """`algo` (a PPOConfig) with a study's overrides: --ppo-set KEY=VALUE, then --seeds and --timesteps.
  Unknown keys and invalid values are one-line ConfigErrors (PPOConfig checks itself). The two keys
  with flags of their own are refused in --ppo-set: where both were given (and always for the consensus
  study's seeds, which apply to imitation too) the flag won without a word."""
  from mjx_graphrl.config import build_config
  from mjx_graphrl.errors import ConfigError

  for key, flag in (("num_seeds", "--seeds"), ("total_timesteps", "--timesteps")):
    if key in (ppo_set or {}):
      raise ConfigError(f"--ppo-set: set {key} with {flag}")

  changes = {**(ppo_set or {}), **{k: v for k, v in (("num_seeds", seeds), ("total_timesteps", timesteps))
                                   if v is not None}}
  return build_config(type(algo), {**dataclasses.asdict(algo), **changes}, "ppo") if changes else algo


def run_config(env: str, env_overrides: dict, policy: str, policy_overrides: dict, algo, seed: int) -> dict:
  """The resolved config as train.py writes it, so that `python -m mjx_graphrl.render` reads the run."""
  return _plain({"env": {"name": env, **env_overrides}, "policy": {"name": policy, **policy_overrides},
                 "algo": {"name": "ppo", **dataclasses.asdict(algo)}, "seed": seed, "resume": None,
                 "run_dir": None})


def same_config(saved: dict, config: dict, algo) -> bool:
  """Whether a run's saved config.yaml (`saved`) is `config` (run_config's): a PPOConfig field added
  since the run was trained, at its default value, still matches (else each new field would retrain
  every study's runs), and the replay switches (ppo.REPLAY_SWITCHES: how, not what) may differ."""
  from mjx_graphrl.algos.ppo import REPLAY_SWITCHES

  if not isinstance(saved.get("algo"), dict):
    return False
  added = {f.name for f in dataclasses.fields(algo) if f.name not in saved["algo"]
           and f.default is not dataclasses.MISSING and _plain(f.default) == config["algo"][f.name]}
  skip_saved, skip_config = set(REPLAY_SWITCHES), added | set(REPLAY_SWITCHES)
  return ({**saved, "algo": {k: v for k, v in saved["algo"].items() if k not in skip_saved}}
          == {**config, "algo": {k: v for k, v in config["algo"].items() if k not in skip_config}})


def train_ppo(runs_dir: Path, env: str, env_overrides: dict, policy: str, policy_overrides: dict, algo,
              seed: int, need_policy: bool = True) -> PPORun:
  """Train `algo.num_seeds` seeds of (env, policy) in one vmapped `run_ppo`, into runs_dir/<env>-<policy>/.

  A run directory that already holds the same config is taken up where it stopped, so that an
  interrupted study (Ctrl-C, or a time limit) continues rather than starts over: reused as it is when
  its final checkpoint or final policy/ is there (results copied without checkpoints, to save space,
  keep policy/), resumed from its latest checkpoint when the run stopped part-way. need_policy=False
  (studies that read only metrics.csv) also reuses a run whose metrics reached the last update with
  neither left. Any other run directory is trained again from scratch, an old run that trained kept as
  <env>-<policy>.replaced-<n>/ (a line says why it was not reused).
  """
  import shutil

  import yaml

  from mjx_graphrl.algos.ppo_run import run_ppo

  run_dir = Path(runs_dir) / f"{env}-{policy}"
  config = run_config(env, env_overrides, policy, policy_overrides, algo, seed)
  text = yaml.safe_dump(config, sort_keys=False)
  try:  # a config.yaml cut short by a kill (empty, or not YAML) is no config: trained again
    saved = yaml.safe_load((run_dir / "config.yaml").read_text()) if (run_dir / "config.yaml").is_file() else None
  except yaml.YAMLError:
    saved = None
  same = isinstance(saved, dict) and same_config(saved, config, algo)
  latest = checkpoint.latest(run_dir / "checkpoints") if same else None
  done = int(latest.name) if latest is not None else 0
  finished = same and logged_updates(run_dir) == algo.num_updates
  saved = checkpoint.latest(run_dir / "policy") if finished else None
  if same and (done == algo.num_updates or (saved is not None and int(saved.name) == algo.num_updates)
               or (finished and latest is None and not need_policy)):
    print(f"reusing {run_dir} (complete)", flush=True)
    return PPORun(env, policy, env_overrides, policy_overrides, run_dir)
  if 0 < done < algo.num_updates:
    print(f"resuming {run_dir} from update {done} of {algo.num_updates}", flush=True)
  else:
    if (run_dir / "metrics.csv").is_file():  # a run that trained: say why it is not reused, and keep it
      why = ("other settings" if not same else
             "no saved policy, which this study reads" if finished else "no checkpoint to resume from")
      names = (run_dir.with_name(f"{run_dir.name}.replaced-{n}") for n in itertools.count(1))
      aside = next(p for p in names if not p.exists())
      run_dir.rename(aside)
      print(f"training {run_dir} from scratch: it held a run with {why}, now kept as {aside}", flush=True)
    shutil.rmtree(run_dir, ignore_errors=True)
    run_dir.mkdir(parents=True)
    (run_dir / "config.yaml").write_text(text)
  result = run_ppo(run_dir, seed, env, env_overrides, policy, policy_overrides, algo, tensorboard=False,
                   resume=str(run_dir) if done else None, cli="study")
  if result["stop_requested"]:  # Ctrl-C: stop the study too (a run it left whole is reused next time)
    raise KeyboardInterrupt
  return PPORun(env, policy, env_overrides, policy_overrides, run_dir)


def eval_rows(run_dir: str | Path) -> list[dict]:
  """The rows of run_dir/metrics.csv that hold an evaluation ([] where there is no metrics.csv)."""
  return evaluation_rows(Path(run_dir) / "metrics.csv")


def logged_updates(run_dir: Path) -> int:
  """The last update with an evaluation in run_dir/metrics.csv (0 where there is none)."""
  return max((int(r["update"]) for r in eval_rows(run_dir)), default=0)


def train_pairs(runs_dir: Path, pairs, env_overrides: dict, policy_overrides: dict, algo, seed: int,
                need_policy: bool = True):
  """`train_ppo` for each (env, policy) in `pairs`, with progress lines. Returns (runs, curves):
  {(env, policy): PPORun} and {(env, policy): eval_curve of that run}."""
  runs = {}
  for i, (env, policy) in enumerate(pairs):
    print(f"[{i + 1}/{len(pairs)}] {env} {policy}", flush=True)
    runs[(env, policy)] = train_ppo(runs_dir, env, env_overrides, policy, policy_overrides.get(policy, {}),
                                    algo, seed, need_policy)
  return runs, {pair: eval_curve(r.run_dir) for pair, r in runs.items()}


def eval_curve(run_dir: str | Path) -> tuple[np.ndarray, np.ndarray]:
  """The deterministic evaluations of a PPO run: env steps [E] and per-seed returns [E, S] (a seed's
  non-finite return stays NaN, left out of mean_ci; the others' returns at that evaluation are kept)."""
  rows = eval_rows(run_dir)
  seeds = sorted((k for k in rows[0] if k.startswith("eval_return_seed")), key=lambda k: int(k[16:]))
  steps = np.array([int(r["env_steps"]) for r in rows])
  returns = np.array([[float(r[k]) if r[k] not in ("", None) else np.nan for k in seeds] for r in rows])
  return steps, returns


def final_eval_length(run_dir: str | Path) -> float:
  """Mean episode length (over seeds) of a PPO run's last evaluation, from its metrics.csv."""
  return float(eval_rows(run_dir)[-1]["eval_length"])


def plot_return_curves(ax, curves: dict[str, tuple[np.ndarray, np.ndarray]], title: str) -> None:
  """Mean return over seeds with its 95% t-interval as a band, one line per label.
  curves[label] = (env steps [E], returns [E, S])."""
  for i, (label, (steps, returns)) in enumerate(curves.items()):
    mean, low, high = mean_ci(returns, axis=1)
    colour = f"C{i}"
    ax.plot(steps, mean, "o-", ms=3, color=colour, label=f"{label} ({returns.shape[1]} seeds)")
    if np.isfinite(low).any():
      ax.fill_between(steps, low, high, color=colour, alpha=0.2, lw=0)
  ax.set_title(title, fontsize=10)
  ax.set_xlabel("env steps")
  ax.set_ylabel("evaluation return")
  ax.grid(True, alpha=0.3)
  ax.legend(fontsize=7)


def figure(num: int, cols: int = 3, size: tuple[float, float] = (4.6, 3.4)):
  """A grid of `num` panels (the unused ones switched off), on a Figure of its own (no pyplot, as plots.py)."""
  from matplotlib.figure import Figure

  cols = min(cols, num)
  rows = (num + cols - 1) // cols
  fig = Figure(figsize=(size[0] * cols, size[1] * rows))
  axes = fig.subplots(rows, cols, squeeze=False)
  for ax in list(axes.flat)[num:]:
    ax.axis("off")
  return fig, list(axes.flat)[:num]


def save(fig, path: Path) -> Path:
  fig.tight_layout()
  fig.savefig(path, dpi=110)
  return path

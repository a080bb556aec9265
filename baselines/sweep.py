"""Seed and hyperparameter sweeps of ``train`` on Ray Tune, benchmarked against the PID in one table.

Usage::

    python -m sixdof.baselines.sweep --env QuadHover-v0 --algo ppo --seeds 0-4 \\
        [--grid learning_rate=1e-4,3e-4 n_steps=64,128] [--timesteps N] [--hyperparams key:value ...] \\
        [--env-kwargs k=v ...] [--scenarios nominal wind ...] [--episodes 16] [--eval-seed 0] [--steps N] \\
        [--address ray://host:10001 | auto] [--num-cpus N] [--cpus-per-trial 1] [--out runs/sweep] \\
        [--max-wall-time S] [--eval-freq 0]

Trials are the cartesian product of the ``--grid`` points and the ``--seeds`` (``0-4``, ``0,2,5``, ``3``,
or ``0-2,7``). ``--grid KEY=V1,V2`` takes any ``--hyperparams`` key (values parsed the same way, as YAML;
commas inside ``[...]``/``{...}`` do not split); a grid point is merged over ``--hyperparams``, which is
merged over the YAML entry of ``--algo`` (``baselines/hyperparams/<algo>.yaml``). ``--algo`` is any
algorithm :func:`sixdof.baselines.train.train` knows (:data:`sixdof.baselines.train.ALGOS`).

A trial (:func:`run_trial`, one Ray Tune function trial holding ``--cpus-per-trial`` CPUs) calls
:func:`sixdof.baselines.train.train` (no progress bar, no TensorBoard, no checkpoints; ``--eval-freq`` > 0
keeps SB3's best evaluated policy) into ``<out>/trials/p<point>_s<seed>``, then benchmarks the policy to
load with :func:`sixdof.baselines.evaluate.evaluate` on the scenario suite
(:func:`sixdof.baselines.scenarios.scenario_suite`, or ``--scenarios``): ``--episodes`` episodes per
scenario, episode k reset with ``--eval-seed + k``. The PID faces the same episodes; it is evaluated once, on
the driver, before the trials start (this also checks the evaluation setup and warms the JIT cache).
``--env-kwargs`` apply to training and evaluation, as in ``train`` and ``evaluate`` (``backend`` and
``render_mode`` only to training). ``--max-wall-time`` caps each trial's training time [s].

Ray: a local instance by default (``--num-cpus``, default all cores); ``--address auto`` or
``ray://host:10001`` (Ray Client) joins an existing cluster, whose nodes need sixdof and ``ray[tune]``
installed (``pip install 'sixdof[sweep]'``) and, for the trained policies to land in one place, ``--out``
on a filesystem all nodes share (the tables are built from the results Ray sends back either way).

Outputs in ``--out`` (a fresh ``<out>_1``, ``<out>_2``, ... when it exists and is not empty):

* ``sweep.csv``: one row per trial: grid values, seed, timesteps, train wall time, and per scenario the
  learned RMSE (mean and std over episodes), the PID RMSE, their ratio, success rates and effort;
* ``sweep_points.csv``: one row per grid point: mean and std over seeds per scenario, the score (mean
  over scenarios of the learned/PID RMSE ratio; < 1 beats the PID) and which point is best;
* ``sweep.md``: both tables in Markdown and the best grid point (also printed at the end);
* ``sweep.json`` (the settings), ``pid/`` (the PID benchmark tables), ``trials/<name>/`` (each train run
  directory, with ``trial.json`` and its ``eval/`` tables) and ``ray/`` (Ray Tune's experiment folder).

A user error (unknown env id, env kwarg, hyperparameter or scenario, a bad ``--seeds`` / ``--grid``) is one
line on stderr and exit status 2, before Ray starts; a failed trial is a row with its error, exit status 1.
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
import math
import os
import re
import shlex
import sys
import time
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

__all__ = ["SweepResult", "parse_seeds", "parse_grid", "grid_points", "run_trial", "run_sweep", "main"]

PROG = "python -m sixdof.baselines.sweep"


def parse_seeds(text: str) -> list[int]:
    """``"0-4"`` -> [0, 1, 2, 3, 4]; ``"0,2,5"``; ``"3"``; ``"0-2,7"``. Raises ValueError."""
    seeds: list[int] = []
    for part in text.replace(" ", "").split(","):
        m = re.fullmatch(r"(\d+)(?:-(\d+))?", part)
        if not m:
            raise ValueError(f"--seeds {text!r}: expected e.g. 0-4, 0,2,5 or 3 (non-negative integers)")
        lo, hi = int(m.group(1)), int(m.group(2) if m.group(2) is not None else m.group(1))
        if hi < lo:
            raise ValueError(f"--seeds {text!r}: empty range {part}")
        seeds += range(lo, hi + 1)
    if len(set(seeds)) != len(seeds):
        raise ValueError(f"--seeds {text!r}: a seed is repeated")
    return seeds


def _split_top(text: str) -> list[str]:
    """Split on commas outside brackets and quotes: ``"[64, 64],[32]"`` -> ``["[64, 64]", "[32]"]``."""
    parts, depth, quote, cur = [], 0, "", ""
    for ch in text:
        if quote:
            quote = "" if ch == quote else quote
        elif ch in "'\"":
            quote = ch
        elif ch in "[{(":
            depth += 1
        elif ch in "]})":
            depth -= 1
        elif ch == "," and depth == 0:
            parts.append(cur)
            cur = ""
            continue
        cur += ch
    return parts + [cur]


def parse_grid(items: Sequence[str] | None) -> dict[str, list[Any]]:
    """``["learning_rate=1e-4,3e-4", "n_steps=64,128"]`` -> ``{"learning_rate": [1e-4, 3e-4], "n_steps": [64,
    128]}`` (values parsed as ``--hyperparams`` values; ``KEY:V1,V2`` is accepted too). Raises ValueError."""
    from sixdof.baselines.train import parse_overrides

    grid: dict[str, list[Any]] = {}
    for item in items or ():
        m = re.fullmatch(r"\s*([A-Za-z_]\w*)\s*[=:](.*)", item, flags=re.S)
        if not m or not m.group(2).strip():
            raise ValueError(f"--grid {item!r}: expected KEY=V1,V2,... (e.g. learning_rate=1e-4,3e-4)")
        key = m.group(1)
        if key in grid:
            raise ValueError(f"--grid: key {key!r} given twice")
        values = [v.strip() for v in _split_top(m.group(2))]
        if any(not v for v in values):
            raise ValueError(f"--grid {item!r}: empty value")
        try:
            grid[key] = [parse_overrides([f"{key}:{v}"])[key] for v in values]
        except ValueError as exc:
            raise ValueError(f"--grid {key}: {exc}") from None
    return grid


def grid_points(grid: Mapping[str, Sequence[Any]]) -> list[dict[str, Any]]:
    """The cartesian product of the grid (the last key varies fastest); ``[{}]`` for an empty grid."""
    keys = list(grid)
    return [dict(zip(keys, combo)) for combo in itertools.product(*(grid[k] for k in keys))]


def _show(value: Any) -> str:
    return value if isinstance(value, str) else json.dumps(value, default=str)


def _benchmark(spec: Mapping[str, Any], policies: Sequence[str | Path], pid: bool, out: Path) -> dict[str, dict]:
    """Per scenario name: the :func:`~sixdof.baselines.evaluate.evaluate` summary row of the single agent."""
    from sixdof.baselines.evaluate import evaluate

    env_id = spec["env_id"]
    res = evaluate([env_id], {env_id: list(policies)}, pid=pid, episodes=spec["episodes"], seed=spec["eval_seed"],
                   scenarios=spec["scenarios"], steps=spec["steps"], out=out, plots=False,
                   env_kwargs=spec["eval_env_kwargs"] or None, verbose=False)
    keys = ("rmse", "rmse_std", "success", "effort")
    return {r["scenario"]: {k: float(r[k]) for k in keys} for r in res["summary"]}


def run_trial(spec: Mapping[str, Any], point: Mapping[str, Any], seed: int, run_dir: str | Path) -> dict[str, Any]:
    """Train ``spec["algo"]`` on ``spec["env_id"]`` with ``point`` over ``spec["hyperparams"]`` and ``seed``
    into ``run_dir``, then benchmark the policy to load; returns (and writes to ``trial.json``) the metrics."""
    t0 = time.perf_counter()
    threads = max(int(spec.get("cpus_per_trial", 1)), 1)
    try:
        import torch

        torch.set_num_threads(threads)
    except ImportError:  # pragma: no cover - a trainer without torch
        pass
    from sixdof.baselines.train import train

    run_dir = Path(run_dir)
    res = train(spec["algo"], spec["env_id"], spec["timesteps"], int(seed),
                hyperparams={**spec["hyperparams"], **point}, env_kwargs=spec["env_kwargs"], run_dir=run_dir,
                eval_freq=spec["eval_freq"], save_freq=0, progress_bar=False, tensorboard=False, verbose=0,
                command=spec["command"], max_wall_time=spec["max_wall_time"], env_kwargs_cli=spec["env_kwargs_cli"])
    load = res.load_path or res.best_policy_path or res.policy_path
    t1 = time.perf_counter()
    scen = _benchmark(spec, [load], pid=False, out=run_dir / "eval")
    metrics = {"seed": int(seed), "timesteps": int(res.timesteps), "train_wall_s": float(res.wall_time_s),
               "eval_wall_s": time.perf_counter() - t1, "trial_wall_s": time.perf_counter() - t0,
               "run_dir": str(run_dir), "load_path": str(load), "hostname": os.uname().nodename, "scenarios": scen}
    (run_dir / "trial.json").write_text(json.dumps({"point": point, **metrics}, indent=1, default=str))
    return metrics


def _tune_trainable(config: dict[str, Any], spec: Mapping[str, Any]) -> None:
    """The Ray Tune function trainable: ``config = {"point": index, "seed": seed}``."""
    from ray import tune

    i = int(config["point"])
    name = _trial_name(i, int(config["seed"]))
    tune.report(run_trial(spec, spec["points"][i], int(config["seed"]), Path(spec["out"]) / "trials" / name))


def _trial_name(point: int, seed: int) -> str:
    return f"p{point}_s{seed}"


@dataclasses.dataclass
class SweepResult:
    """What :func:`run_sweep` produced: rows as in ``sweep.csv`` / ``sweep_points.csv``."""

    out: Path
    trials: list[dict[str, Any]]
    points: list[dict[str, Any]]
    pid: dict[str, dict[str, float]]  # scenario -> PID metrics
    best: dict[str, Any] | None  # the best row of ``points``
    markdown: str
    files: list[Path]
    failed: int


def _fresh_dir(out: Path) -> Path:
    run, i = out, 1
    while run.exists() and any(run.iterdir()):
        run = Path(f"{out}_{i}")
        i += 1
    return run


def run_sweep(spec: dict[str, Any], address: str | None = None, num_cpus: int | None = None,
              verbose: int = 1) -> SweepResult:
    """Run the sweep described by ``spec`` (as built by the CLI: env_id, algo, timesteps, seeds, grid, points,
    hyperparams, env_kwargs, eval_env_kwargs, scenarios, episodes, eval_seed, steps, cpus_per_trial,
    eval_freq, max_wall_time, out, command, env_kwargs_cli) on Ray Tune; writes and returns the tables."""
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    import ray
    from ray import tune

    out = Path(spec["out"])
    (out / "trials").mkdir(parents=True, exist_ok=True)
    (out / "sweep.json").write_text(json.dumps({k: v for k, v in spec.items() if k != "env_kwargs"}, indent=1,
                                               default=str))
    t0 = time.perf_counter()
    started = not ray.is_initialized()
    if started:  # before JAX starts its threads in this process (Ray forks helpers)
        kw: dict[str, Any] = {"address": address} if address else {"address": "local", "num_cpus": num_cpus}
        ray.init(include_dashboard=False, ignore_reinit_error=True, **kw)
    try:
        t1 = time.perf_counter()
        pid = _benchmark(spec, [], pid=True, out=out / "pid")
        print(f"PID benchmark ({time.perf_counter() - t1:.1f} s): "
              + ", ".join(f"{s} RMSE {m['rmse']:.3f}" for s, m in pid.items()), flush=True)
        trainable = tune.with_resources(tune.with_parameters(_tune_trainable, spec=spec),
                                        {"cpu": float(spec["cpus_per_trial"])})
        tuner = tune.Tuner(
            trainable,
            param_space={"point": tune.grid_search(list(range(len(spec["points"])))),
                         "seed": tune.grid_search(list(spec["seeds"]))},
            tune_config=tune.TuneConfig(trial_dirname_creator=lambda t: _trial_name(t.config["point"], t.config["seed"]),
                                        trial_name_creator=lambda t: _trial_name(t.config["point"], t.config["seed"])),
            run_config=tune.RunConfig(name="ray", storage_path=str(out.resolve()), verbose=verbose),
        )
        grid = tuner.fit()
        results = [(r.config or {}, r.metrics or {}, r.error) for r in (grid[k] for k in range(len(grid)))]
    finally:
        if started:
            ray.shutdown()
    trials = _trial_rows(spec, results, pid)
    points = _point_rows(spec, trials, pid)
    best = min((p for p in points if math.isfinite(p["score"])), key=lambda p: p["score"], default=None)
    for p in points:
        p["best"] = p is best
    md = _markdown(spec, trials, points, pid, best, time.perf_counter() - t0)
    from sixdof.baselines.evaluate import write_csv

    files = [write_csv(out / "sweep.csv", trials), write_csv(out / "sweep_points.csv", points), out / "sweep.md"]
    (out / "sweep.md").write_text(md)
    return SweepResult(out, trials, points, pid, best, md, files, sum(t["status"] != "ok" for t in trials))


_NAN_PID = {"rmse": math.nan, "rmse_std": math.nan, "success": math.nan, "effort": math.nan}


def _trial_rows(spec: Mapping[str, Any], results: Sequence[tuple[Mapping, Mapping, Any]],
                pid: Mapping[str, Mapping[str, float]]) -> list[dict[str, Any]]:
    rows = []
    for config, m, error in sorted(results, key=lambda r: (r[0].get("point", 0), r[0].get("seed", 0))):
        i, seed = int(config.get("point", -1)), int(config.get("seed", -1))
        ok = error is None and "scenarios" in m
        row: dict[str, Any] = {"trial": _trial_name(i, seed), "point": i,
                               **{k: _show(v) for k, v in (spec["points"][i] if i >= 0 else {}).items()},
                               "seed": seed, "status": "ok" if ok else "error"}
        row.update({k: m.get(k, math.nan) for k in ("timesteps", "train_wall_s", "eval_wall_s", "trial_wall_s")})
        for sc in spec["scenarios"]:
            s, p = (m.get("scenarios") or {}).get(sc, _NAN_PID), pid.get(sc, _NAN_PID)
            row.update({f"rmse_{sc}": s["rmse"], f"rmse_std_{sc}": s["rmse_std"], f"pid_rmse_{sc}": p["rmse"],
                        f"ratio_{sc}": s["rmse"] / p["rmse"] if p["rmse"] > 0 else math.nan,
                        f"success_{sc}": s["success"], f"pid_success_{sc}": p["success"],
                        f"effort_{sc}": s["effort"], f"pid_effort_{sc}": p["effort"]})
        row.update(run_dir=m.get("run_dir", ""), load_path=m.get("load_path", ""), hostname=m.get("hostname", ""),
                   error="" if ok else _error_line(error))
        rows.append(row)
    return rows


def _error_line(error: Any) -> str:
    """The last line of a Ray trial error (the exception), without terminal colour codes."""
    lines = [ln.strip() for ln in re.sub(r"\x1b\[[0-9;]*m", "", str(error or "no result")).splitlines() if ln.strip()]
    return (lines[-1] if lines else "no result")[:300]


def _mean_std(values: Sequence[float]) -> tuple[float, float]:
    v = np.asarray([x for x in values if math.isfinite(x)], dtype=np.float64)
    return (float(v.mean()), float(v.std())) if v.size else (math.nan, math.nan)


def _point_rows(spec: Mapping[str, Any], trials: Sequence[Mapping[str, Any]],
                pid: Mapping[str, Mapping[str, float]]) -> list[dict[str, Any]]:
    rows = []
    for i, point in enumerate(spec["points"]):
        mine = [t for t in trials if t["point"] == i and t["status"] == "ok"]
        row: dict[str, Any] = {"point": f"p{i}", **{k: _show(v) for k, v in point.items()},
                               "seeds": " ".join(str(t["seed"]) for t in mine), "n_seeds": len(mine)}
        ratios = []
        for sc in spec["scenarios"]:
            mean, std = _mean_std([t[f"rmse_{sc}"] for t in mine])
            p = pid.get(sc, _NAN_PID)
            ratios.append(mean / p["rmse"] if p["rmse"] > 0 else math.nan)
            row.update({f"rmse_{sc}": mean, f"rmse_std_{sc}": std, f"ratio_{sc}": ratios[-1],
                        f"success_{sc}": _mean_std([t[f"success_{sc}"] for t in mine])[0],
                        f"effort_{sc}": _mean_std([t[f"effort_{sc}"] for t in mine])[0]})
        row["score"] = float(np.mean(ratios)) if ratios and all(math.isfinite(r) for r in ratios) else math.nan
        rows.append(row)
    return rows


def _cell(rmse: float, ratio: float, success: float, std: float | None = None) -> str:
    if not math.isfinite(rmse):
        return "n/a"
    spread = f" ± {std:.3f}" if std is not None and math.isfinite(std) else ""
    return f"{rmse:.3f}{spread} ({ratio:.2f}x, {100 * success:.0f} %)"


def _markdown(spec: Mapping[str, Any], trials: Sequence[Mapping[str, Any]], points: Sequence[Mapping[str, Any]],
              pid: Mapping[str, Mapping[str, float]], best: Mapping[str, Any] | None, wall: float) -> str:
    from sixdof.baselines.scenarios import ENV_METRICS

    em = ENV_METRICS.get(spec["env_id"], {"error_key": "position_error", "unit": "m"})
    keys, scen = list(spec["grid"]), list(spec["scenarios"])
    n_ok = sum(t["status"] == "ok" for t in trials)
    lines = [f"# Sweep: {spec['algo']} on {spec['env_id']}", "",
             f"{len(trials)} trials ({len(spec['points'])} grid points x seeds {' '.join(map(str, spec['seeds']))}), "
             f"{n_ok} finished, {wall:.0f} s on Ray ({spec['ray']}); timesteps "
             f"{spec['timesteps'] if spec['timesteps'] is not None else 'from the YAML'} per trial. Evaluation: "
             f"{spec['episodes']} episodes per scenario, seeds {spec['eval_seed']}..{spec['eval_seed'] + spec['episodes'] - 1}, "
             "the same for every trial and the PID.", "",
             f"Cells: RMSE of `{em['error_key']}` [{em['unit']}] (learned / PID RMSE ratio, success rate); "
             "score = mean over scenarios of the ratio (< 1: beats the PID).", "",
             f"Command: `{spec['command']}`", "", "## Trials", ""]
    heads = ["trial", *keys, "seed", "timesteps", "train [s]", *scen]
    lines += ["| " + " | ".join(heads) + " |", "|" + "---|" * len(heads)]
    lines.append("| " + " | ".join(["PID", *[""] * (len(keys) + 3),
                                    *[_cell(pid.get(s, _NAN_PID)["rmse"], 1.0, pid.get(s, _NAN_PID)["success"]) for s in scen]]) + " |")
    for t in trials:
        cells = [t["trial"], *[str(t.get(k, "")) for k in keys], str(t["seed"])]
        if t["status"] != "ok":
            cells += ["", "", f"failed: {t['error'][:120]}", *[""] * (len(scen) - 1)]
        else:
            cells += [str(t["timesteps"]), f"{t['train_wall_s']:.1f}",
                      *[_cell(t[f"rmse_{s}"], t[f"ratio_{s}"], t[f"success_{s}"]) for s in scen]]
        lines.append("| " + " | ".join(c.replace("|", "/") for c in cells) + " |")
    lines += ["", "## Grid points (mean ± std over seeds)", ""]
    heads = ["point", *keys, "seeds", *scen, "score"]
    lines += ["| " + " | ".join(heads) + " |", "|" + "---|" * len(heads)]
    for p in points:
        cells = [p["point"] + (" (best)" if p.get("best") else ""), *[str(p.get(k, "")) for k in keys], p["seeds"] or "-",
                 *[_cell(p[f"rmse_{s}"], p[f"ratio_{s}"], p[f"success_{s}"], p[f"rmse_std_{s}"]) for s in scen],
                 f"{p['score']:.3f}" if math.isfinite(p["score"]) else "n/a"]
        lines.append("| " + " | ".join(c.replace("|", "/") for c in cells) + " |")
    lines.append("")
    if best is not None:
        desc = ", ".join(f"{k}={best[k]}" for k in keys) or "the only grid point"
        lines.append(f"Best grid point: {best['point']} ({desc}): score {best['score']:.3f} "
                     f"({'beats' if best['score'] < 1 else 'does not beat'} the PID on average).")
    else:
        lines.append("Best grid point: none (no trial finished).")
    return "\n".join(lines) + "\n"


def _parser() -> argparse.ArgumentParser:
    from sixdof.baselines.train import ALGOS, ENV_KWARGS_HELP, OneLineParser, known_env_ids

    p = OneLineParser(prog=PROG, description=(__doc__ or "").split("\n\n")[0],
                      formatter_class=argparse.RawDescriptionHelpFormatter,
                      epilog="env ids: " + ", ".join(known_env_ids()))
    p.add_argument("--env", default="QuadHover-v0", help="env id (default QuadHover-v0)")
    p.add_argument("--algo", choices=ALGOS, default="ppo")
    p.add_argument("--seeds", default="0-2", help="training seeds: 0-4, 0,2,5 or 3 (default 0-2)")
    p.add_argument("--grid", nargs="*", default=[], metavar="KEY=V1,V2", help="hyperparameter grid")
    p.add_argument("--timesteps", "-n", type=float, default=None, help="per trial (default: YAML n_timesteps)")
    p.add_argument("--hyperparams", "-params", nargs="*", default=[], metavar="KEY:VALUE",
                   help="overrides of the YAML entry for every trial (as in train)")
    p.add_argument("--env-kwargs", nargs="*", default=[], metavar="KEY=VALUE", help=ENV_KWARGS_HELP)
    p.add_argument("--scenarios", nargs="*", default=None, help="evaluation scenarios (default: the whole suite)")
    p.add_argument("--episodes", type=int, default=16, help="evaluation episodes per scenario (default 16)")
    p.add_argument("--eval-seed", type=int, default=0, help="first evaluation seed (episode k: seed + k)")
    p.add_argument("--steps", type=int, default=None, help="evaluation episode length cap (default: the env's)")
    p.add_argument("--eval-freq", type=int, default=0, help="train's in-training evaluation every N steps (0: never)")
    p.add_argument("--address", default=None, help="existing Ray cluster: auto, HOST:PORT or ray://HOST:10001")
    p.add_argument("--num-cpus", type=int, default=None, help="CPUs of the local Ray instance (default: all)")
    p.add_argument("--cpus-per-trial", type=float, default=1.0, help="CPUs each trial holds (default 1)")
    p.add_argument("--out", default="runs/sweep", help="output folder (default runs/sweep)")
    p.add_argument("--max-wall-time", type=float, default=None, metavar="S", help="training time cap per trial [s]")
    p.add_argument("--ray-verbose", type=int, default=1, choices=(0, 1, 2), help="Ray Tune progress output")
    return p


def _or_cli(label: str, fn: Any, *args: Any) -> Any:
    """``fn(*args)``, a ValueError becoming a CLIError ``label + message``."""
    from sixdof.baselines.train import CLIError

    try:
        return fn(*args)
    except ValueError as exc:
        raise CLIError(f"{label}{exc}") from None


def _build_spec(args: argparse.Namespace, argv: Sequence[str]) -> dict[str, Any]:
    """Validate the command line (without starting Ray) into the sweep spec; raises CLIError."""
    from sixdof.baselines import train as tr
    from sixdof.baselines.scenarios import scenario_suite

    tr.check_env_id(args.env)
    seeds, grid = _or_cli("", parse_seeds, args.seeds), _or_cli("", parse_grid, args.grid)
    overrides = _or_cli("--hyperparams: ", tr.parse_overrides, args.hyperparams)
    suite = _or_cli("--scenarios: ", scenario_suite, args.env, args.scenarios)
    if args.timesteps is not None and (args.timesteps < 0 or args.timesteps != int(args.timesteps)):
        raise tr.CLIError(f"--timesteps must be a non-negative whole number, got {args.timesteps:g}")
    for name, value, low in (("--episodes", args.episodes, 1), ("--num-cpus", args.num_cpus, 1),
                             ("--steps", args.steps, 1), ("--eval-freq", args.eval_freq, 0)):
        if value is not None and value < low:
            raise tr.CLIError(f"{name} must be >= {low}, got {value}")
    if args.cpus_per_trial <= 0:
        raise tr.CLIError(f"--cpus-per-trial must be > 0, got {args.cpus_per_trial:g}")
    if args.address and args.num_cpus is not None:
        raise tr.CLIError("--num-cpus sizes a local Ray instance; a cluster given with --address has its own")
    try:
        import ray.tune  # noqa: F401
    except ImportError:
        raise tr.CLIError("ray[tune] is not installed: pip install 'ray[tune]' (or 'sixdof[sweep]')") from None
    env_kwargs = tr.parse_env_kwargs(args.env_kwargs)
    tr.check_env_kwargs(args.env, env_kwargs, exclude=("render_mode",))
    for label, keys in (("--hyperparams", overrides), ("--grid", {k: v[0] for k, v in grid.items()})):
        try:
            tr._check_hyperparams(args.algo, keys)
        except tr.CLIError as exc:
            raise tr.CLIError(str(exc).replace("--hyperparams", label, 1)) from None
    points = grid_points(grid)
    checked = {json.dumps(env_kwargs, sort_keys=True, default=repr)}
    for point in points:
        hp = _or_cli(f"--grid {_show(point)}: " if point else "--hyperparams: ", tr.load_hyperparams, args.algo,
                     args.env, {**overrides, **point})
        if env_kwargs.get("backend", "jax") not in ("jax", "native") and hp.get("vec_env", "native") == "native":
            raise tr.CLIError(f"--env-kwargs backend={env_kwargs['backend']!r}: the native vector env (vec_env: "
                              "native) runs on backend 'jax' or 'native'; use --hyperparams vec_env:dummy for another backend")
        ekw = {**(hp.get("env_kwargs") or {}), **env_kwargs}
        key = json.dumps(ekw, sort_keys=True, default=repr)
        if key not in checked:  # the YAML entry's (or the grid's) env_kwargs under the command line's
            tr.check_env_kwargs(args.env, ekw, label=f"env_kwargs of the {args.algo} hyperparameters")
            checked.add(key)
    out = _fresh_dir(Path(args.out))
    return {
        "env_id": args.env, "algo": args.algo, "timesteps": None if args.timesteps is None else int(args.timesteps),
        "seeds": seeds, "grid": grid, "points": points, "hyperparams": overrides, "env_kwargs": env_kwargs,
        "env_kwargs_cli": list(args.env_kwargs),
        "eval_env_kwargs": {k: v for k, v in env_kwargs.items() if k not in ("backend", "render_mode")},
        "scenarios": [s.name for s in suite], "episodes": args.episodes, "eval_seed": args.eval_seed,
        "steps": args.steps, "eval_freq": args.eval_freq, "cpus_per_trial": args.cpus_per_trial,
        "max_wall_time": args.max_wall_time, "out": str(out.resolve()),
        "ray": args.address or f"local, {args.num_cpus or os.cpu_count()} CPUs",
        "command": f"{PROG} " + " ".join(shlex.quote(a) for a in argv),
    }


def _main(argv: list[str]) -> SweepResult:
    args = _parser().parse_args(argv)
    spec = _build_spec(args, argv)
    print(f"sweep: {len(spec['points'])} grid points x {len(spec['seeds'])} seeds = "
          f"{len(spec['points']) * len(spec['seeds'])} trials -> {spec['out']}", flush=True)
    res = run_sweep(spec, address=args.address, num_cpus=args.num_cpus, verbose=args.ray_verbose)
    print("\n" + res.markdown)
    for f in res.files:
        print(f"wrote {f}")
    if res.failed:
        sys.stderr.write(f"{PROG}: {res.failed} of {len(res.trials)} trials failed (see {res.out / 'sweep.md'})\n")
    return res


def main(argv: Sequence[str] | None = None) -> SweepResult:
    """The CLI (see the module docstring): a user error is one line on stderr and exit 2; failed trials exit 1."""
    from sixdof.baselines.train import run_cli

    argv = list(sys.argv[1:] if argv is None else argv)
    res = run_cli(PROG, lambda: _main(argv))
    if res.failed:
        raise SystemExit(1)
    return res


if __name__ == "__main__":
    # run the importable module's main so Ray pickles the trainable by reference (sixdof.baselines.sweep)
    from sixdof.baselines.sweep import main as _module_main

    _module_main()

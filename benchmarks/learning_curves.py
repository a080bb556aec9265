"""Learning curves of ppo-jax runs against the tuned PID: tracking RMSE over env steps and over wall seconds.

Usage::

    python -m sixdof.benchmarks.learning_curves runs/ppo-jax/QuadHover-v0_s* --out docs/learning_QuadHover-v0.png

Each run directory holds ``curve.csv`` (written by ``python -m sixdof.baselines.train --algo ppo-jax``):
iteration, env steps, wall seconds, mean reward, greedy-policy evaluation RMSE and the PID's RMSE on the
same evaluation episodes, and (runs since the success columns exist) the greedy policy's and the PID's
success rates. The figure has one line per run (training seed) and the PID as a dashed line; the table
printed lists per run the best RMSE, the PID's, the success rates at that eval, and the env steps / wall
seconds at which the policy first reached the PID (or "not reached"). With success columns, only evals whose
success rate is at least the PID's minus the run's ``success_margin`` (``summary.json``, default 0.1) count
for both, as for the run's ``best_policy.zip``.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
from pathlib import Path
from typing import Sequence

__all__ = ["read_curve", "plot_runs", "main"]


def read_curve(run: str | Path) -> list[dict[str, float]]:
    """The rows of ``<run>/curve.csv`` as floats (a missing file or column raises ValueError naming it)."""
    path = Path(run) / "curve.csv"
    if not path.is_file():
        raise ValueError(f"{path}: no such file (not a ppo-jax run directory)")
    with open(path) as f:
        rows = [{k: float(v) for k, v in r.items()} for r in csv.DictReader(f)]
    need = {"env_steps", "wall_s", "eval_rmse", "pid_rmse"}
    if not rows or not need <= set(rows[0]):
        raise ValueError(f"{path}: expected columns {sorted(need)}")
    return rows


def _success_margin(run: Path) -> float:
    summary = run / "summary.json"
    if summary.is_file():
        return float(json.loads(summary.read_text()).get("success_margin", 0.1))
    return 0.1


def _label(run: Path) -> str:
    summary = run / "summary.json"
    if summary.is_file():
        s = json.loads(summary.read_text())
        return f"seed {s.get('seed', '?')}"
    return run.name


def plot_runs(runs: Sequence[str | Path], out: str | Path, title: str | None = None) -> list[dict[str, object]]:
    """Plot the runs' curves into ``out`` (PNG, :func:`sixdof.baselines.ppo_jax.plot_curves`); returns one
    summary row per run."""
    from sixdof.baselines.ppo_jax import eval_rank, plot_curves

    labels = [_label(Path(run)) for run in runs]
    labels = [lab if labels.count(lab) == 1 else Path(run).name for lab, run in zip(labels, runs)]
    curves = dict(zip(labels, (read_curve(run) for run in runs)))
    table: list[dict[str, object]] = []
    for run, rows in zip(runs, curves.values()):
        ev = [r for r in rows if math.isfinite(r["eval_rmse"])]
        has_success = "eval_success" in ev[0] and "pid_success" in ev[0]
        margin = _success_margin(Path(run))
        rank = [eval_rank(r["eval_rmse"], r.get("eval_success", math.nan), r.get("pid_success", math.nan), margin)
                for r in ev]
        first = next((r for r, k in zip(ev, rank) if k[0] and r["eval_rmse"] <= r["pid_rmse"]), None)
        best = ev[max(range(len(ev)), key=lambda i: rank[i])]
        table.append({"run": str(run), "best_rmse": best["eval_rmse"], "pid_rmse": ev[0]["pid_rmse"],
                      "best_success": best["eval_success"] if has_success else None,
                      "pid_success": ev[0]["pid_success"] if has_success else None,
                      "beat_at_steps": first["env_steps"] if first else None,
                      "beat_at_wall_s": first["wall_s"] if first else None})
    plot_curves(curves, out, title or "ppo-jax learning curves")
    return table


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m sixdof.benchmarks.learning_curves", description=__doc__.split("\n\n")[0])
    p.add_argument("runs", nargs="+", help="ppo-jax run directories (with curve.csv)")
    p.add_argument("--out", required=True, help="PNG to write")
    p.add_argument("--title", default=None)
    args = p.parse_args(argv)
    try:
        table = plot_runs(args.runs, args.out, args.title)
    except ValueError as exc:
        print(f"{p.prog}: error: {exc}", file=sys.stderr)
        return 2
    print("| run | best RMSE | PID RMSE | success (best) | PID success | reached the PID at (env steps) | (wall s) |")
    print("|---|---|---|---|---|---|---|")
    pct = lambda x: "-" if x is None else f"{100 * float(x):.0f} %"  # noqa: E731
    for r in table:
        steps = f"{r['beat_at_steps']:.3g}" if r["beat_at_steps"] is not None else "not reached"
        wall = f"{r['beat_at_wall_s']:.0f}" if r["beat_at_wall_s"] is not None else "-"
        print(f"| {r['run']} | {r['best_rmse']:.4f} | {r['pid_rmse']:.4f} | {pct(r['best_success'])} | "
              f"{pct(r['pid_success'])} | {steps} | {wall} |")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

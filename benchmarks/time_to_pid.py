"""Wall-clock and env steps a learner needs to first match the tuned PID (greedy tracking RMSE), on this machine.

Usage::

    python -m sixdof.benchmarks.time_to_pid [--env QuadHover-v0] [--algos ppo-jax,ppo] [--seed 0]
        [--max-wall-time S] [--log-dir runs/time_to_pid] [--threads 1] [--reuse]

Each algorithm trains from its YAML entry (``python -m sixdof.baselines.train --algo A --env ID --seed S``, one
subprocess at a time, run directory ``<log-dir>/<algo>/<env>_s<seed>``); both trainers evaluate the greedy policy
and the PID on the same 16 seeded episodes of the nominal env and record the first evaluation at or below the
PID in ``summary.json`` (``beat_pid_at``: env steps, wall seconds since the start of learning) next to
``curve.csv``. The script then prints one table (algo, env steps and wall seconds to match the PID, best and
final RMSE vs the PID, total steps / learning wall time / process wall time, load averages before and after)
and writes it to ``<log-dir>/time_to_pid_<env>_s<seed>.md`` / ``.json``. ``--reuse`` reads an existing run
directory's summary instead of training again (a run without ``summary.json`` is trained).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any, Sequence

from sixdof.benchmarks.common import print_table

__all__ = ["run_algo", "read_run", "table_rows", "main"]

HEADER = ["algo", "env steps to PID", "wall s to PID", "best RMSE", "final RMSE", "PID RMSE", "best / PID",
          "steps", "learn s", "process s", "load 1-min before / after"]


def _load() -> str:
    try:
        return "/".join(f"{x:.2f}" for x in os.getloadavg())
    except OSError:  # pragma: no cover - not on every platform
        return "n/a"


def run_algo(algo: str, env_id: str, seed: int, log_dir: Path, max_wall_time: float | None = None,
             threads: int | None = 1, extra: Sequence[str] = ()) -> dict[str, Any]:
    """Train ``algo`` on ``env_id`` from its YAML entry in a subprocess; returns {run_dir, process_s, load_before,
    load_after, returncode}."""
    run = log_dir / algo / f"{env_id}_s{seed}"
    cmd = [sys.executable, "-m", "sixdof.baselines.train", "--algo", algo, "--env", env_id, "--seed", str(seed),
           "--run-dir", str(run), "--no-progress-bar", "--no-tensorboard"]
    if max_wall_time is not None:
        cmd += ["--max-wall-time", f"{max_wall_time:g}"]
    if threads and algo != "ppo-jax":
        cmd += ["--threads", str(int(threads))]
    cmd += list(extra)
    print("$ " + " ".join(cmd[1:]), flush=True)
    before = _load()
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, check=False)
    return {"run_dir": str(run), "process_s": time.perf_counter() - t0, "load_before": before, "load_after": _load(),
            "returncode": proc.returncode, "command": " ".join(["python"] + cmd[1:])}


def read_run(run: str | Path) -> dict[str, Any]:
    """The figures of one run directory: its ``summary.json`` (``beat_pid_at``, ``best_eval_rmse``, ``pid_rmse``,
    ``timesteps``, ``wall_time_s``) and the last evaluated RMSE of ``curve.csv``. Raises FileNotFoundError."""
    run = Path(run)
    summary = json.loads((run / "summary.json").read_text())
    final = math.nan
    curve = run / "curve.csv"
    if curve.is_file():
        with open(curve) as f:
            ev = [float(r["eval_rmse"]) for r in csv.DictReader(f) if r.get("eval_rmse") not in (None, "", "nan")]
        ev = [x for x in ev if math.isfinite(x)]
        final = ev[-1] if ev else math.nan
    beat = summary.get("beat_pid_at") or None
    return {"algo": summary.get("algo"), "env_id": summary.get("env_id"), "seed": summary.get("seed"),
            "beat_steps": beat["env_steps"] if beat else None, "beat_wall_s": beat["wall_s"] if beat else None,
            "best_rmse": summary.get("best_eval_rmse"), "final_rmse": final, "pid_rmse": summary.get("pid_rmse"),
            "timesteps": summary.get("timesteps"), "wall_time_s": summary.get("wall_time_s")}


def _f(x: Any, fmt: str) -> str:
    if fmt == ",d" and isinstance(x, (int, float)) and math.isfinite(x):
        return f"{int(x):,d}"
    return "-" if x is None else (format(x, fmt) if isinstance(x, (int, float)) and math.isfinite(x) else "-")


def table_rows(results: Sequence[dict[str, Any]]) -> list[list[str]]:
    """One table row per result (:func:`read_run` figures merged with :func:`run_algo`'s)."""
    rows = []
    for r in results:
        ratio = (r["best_rmse"] / r["pid_rmse"]) if r.get("best_rmse") and r.get("pid_rmse") else None
        rows.append([str(r["algo"]), _f(r["beat_steps"], ",d") if r["beat_steps"] is not None else "not reached",
                     _f(r["beat_wall_s"], ".0f") if r["beat_wall_s"] is not None else "not reached", _f(r["best_rmse"], ".4f"), _f(r["final_rmse"], ".4f"),
                     _f(r["pid_rmse"], ".4f"), _f(ratio, ".3f") if ratio is not None else "-",
                     _f(r["timesteps"], ",d"), _f(r["wall_time_s"], ".0f"), _f(r.get("process_s"), ".0f"),
                     f"{r.get('load_before', '-')} / {r.get('load_after', '-')}"])
    return rows


def main(argv: Sequence[str] | None = None) -> list[dict[str, Any]]:
    """The CLI (see the module docstring); returns one dict per algorithm."""
    p = argparse.ArgumentParser(prog="python -m sixdof.benchmarks.time_to_pid", description=__doc__.split("\n\n")[0])
    p.add_argument("--env", default="QuadHover-v0")
    p.add_argument("--algos", default="ppo-jax,ppo", help="comma-separated (ppo-jax, ppo, sac, td3)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--max-wall-time", type=float, default=1800.0, metavar="S", help="per algorithm (default 1800)")
    p.add_argument("--log-dir", default="runs/time_to_pid")
    p.add_argument("--threads", type=int, default=1, help="torch threads for the SB3 algorithms (default 1)")
    p.add_argument("--reuse", action="store_true", help="read existing run directories instead of training again")
    args = p.parse_args(list(sys.argv[1:] if argv is None else argv))
    log_dir = Path(args.log_dir)
    results = []
    for algo in [a.strip() for a in args.algos.split(",") if a.strip()]:
        run = log_dir / algo / f"{args.env}_s{args.seed}"
        info: dict[str, Any] = {"run_dir": str(run)}
        if not (args.reuse and (run / "summary.json").is_file()):
            info = run_algo(algo, args.env, args.seed, log_dir, args.max_wall_time, args.threads)
            if info["returncode"] != 0:
                print(f"{algo}: training failed (exit status {info['returncode']})", file=sys.stderr)
                continue
        results.append({**read_run(run), **info, "algo": algo})
    if not results:
        raise SystemExit(1)
    title = f"Time to match the tuned PID on {args.env} (seed {args.seed}, max wall {args.max_wall_time:g} s per algo)"
    print("\n" + title + "; RMSE: greedy policy, 16 seeded nominal episodes")
    rows = table_rows(results)
    print_table(HEADER, rows)
    log_dir.mkdir(parents=True, exist_ok=True)
    stem = log_dir / f"time_to_pid_{args.env}_s{args.seed}"
    md = [f"# {title}", "", "| " + " | ".join(HEADER) + " |", "|" + "---|" * len(HEADER)]
    md += ["| " + " | ".join(r) + " |" for r in rows]
    stem.with_suffix(".md").write_text("\n".join(md) + "\n")
    stem.with_suffix(".json").write_text(json.dumps(results, indent=1, default=str) + "\n")
    print(f"wrote {stem.with_suffix('.md')} and {stem.with_suffix('.json')}")
    return results


if __name__ == "__main__":
    main()

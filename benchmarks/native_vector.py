"""Where the time of a ``make_vec(id, N, backend="native")`` step goes: the C batch call (step and reset rows),
the C output pass, and the Python around them.

Run: ``python -m sixdof.benchmarks.native_vector [--ids QuadHover-v0,AUVDepth-v0] [--sizes 1024,4096] [--steps 200]
[--lanes vector,exact,off] [--malloc]``. ``--lanes`` lists the ``native_lanes`` modes to run side by side (default
``vector,off``: the SIMD lane step against one sub-env per call); the "lanes" column says the mode each env runs in
(a mode that cannot be built falls back, :func:`sixdof.envs.native_vector.lane_function`). Each env takes pre-drawn
random actions in [-1, 1] (as ``benchmarks/envs.py``; the episodes that end are reset by the autoreset), and every
``env.step`` is timed together with the two C calls inside it (:mod:`sixdof.envs.native_vector`: ``_run`` and the
engine's ``sd_finish`` pass, wrapped here with timers); the table gives the medians over the steps, in ms, the
steps/s of the median step and those of the mean step (the throughput, with the occasional slow step: page faults
come in bursts). The envs are timed in interleaved rounds of 20 steps, so a drift of the machine's speed moves all
rows alike.

``--malloc`` runs each id alone in fresh processes (as a user's training process holds one vector env) with the
allocator tuning of :func:`sixdof.envs.native_vector.tune_malloc` on (the default) and off
(``SIXDOF_MALLOC_TUNING=off``), in alternating order, two processes each, and gives each row's median env.step and
steps/s (of the median and of the mean step) over its processes (the tuning is per process, so it cannot be
interleaved within one).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from typing import Any, cast

import gymnasium as gym
import numpy as np

import sixdof  # noqa: F401
from sixdof.benchmarks.common import fmt_rate, print_table
from sixdof.envs import native_vector


class _Timed:
    """A callable that adds its wall time to ``self.seconds``."""

    def __init__(self, fn: Any):
        self.fn, self.seconds = fn, 0.0

    def __call__(self, *args: Any) -> Any:
        t0 = time.perf_counter()
        try:
            return self.fn(*args)
        finally:
            self.seconds += time.perf_counter() - t0


def split_rows(ids: list[str], sizes: list[int], steps: int, lanes: tuple[str, ...] = ("vector", "off")) -> list[list[str]]:
    batch_timer = _Timed(native_vector._run)
    setattr(native_vector, "_run", batch_timer)  # NativeBatch looks _run up at call time
    cases: list[tuple[Any, ...]] = []
    try:
        for env_id, n, mode in ((e, n, m) for e in ids for n in sizes for m in lanes):
            venv = gym.make_vec(env_id, num_envs=n, backend="native", native_lanes=mode)
            venv.reset(seed=0)
            engine = cast(Any, venv.unwrapped)._native
            finish_timer = _Timed(engine._finish)
            engine._finish = finish_timer
            shape = cast(tuple[int, ...], venv.single_action_space.shape)
            acts = np.random.default_rng(0).uniform(-1, 1, size=(8, n) + shape).astype(np.float32)
            for k in range(10):  # warm-up
                venv.step(acts[k % 8])
            cases.append((env_id, n, venv, engine, finish_timer, acts, {"step": [], "c": [], "out": [], "resets": []}))
        for _ in range(max(1, steps // 20)):
            for env_id, n, venv, engine, finish_timer, acts, rec in cases:
                for k in range(20):
                    batch_timer.seconds = finish_timer.seconds = 0.0
                    rec["resets"].append(int(engine.needs.sum()))
                    t0 = time.perf_counter()
                    venv.step(acts[k % 8])
                    rec["step"].append(time.perf_counter() - t0)
                    rec["c"].append(batch_timer.seconds)
                    rec["out"].append(finish_timer.seconds)
    finally:
        setattr(native_vector, "_run", batch_timer.fn)
    rows = []
    for env_id, n, venv, _, _, _, rec in cases:
        med = {k: statistics.median(v) for k, v in rec.items() if k != "resets"}
        python = statistics.median(s - c - o for s, c, o in zip(rec["step"], rec["c"], rec["out"]))
        rows.append([env_id, str(n), cast(Any, venv.unwrapped).native_lanes, f"{med['step'] * 1e3:.3f}",
                     f"{med['c'] * 1e3:.3f}", f"{med['out'] * 1e3:.3f}",
                     f"{python * 1e3:.3f}", f"{statistics.mean(rec['resets']):.1f}", fmt_rate(n / med["step"]),
                     fmt_rate(n / statistics.mean(rec["step"]))])
        venv.close()
    return rows


HEADER = ["env id", "N", "lanes", "env.step", "C step + reset rows", "C output pass", "Python", "resets per step",
          "steps/s", "steps/s, mean"]


def malloc_rows(ids: list[str], argv: list[str], processes: int = 2) -> list[list[str]]:
    """The table of ``argv`` for each id alone in fresh processes, with the malloc tuning on and off (see the
    module doc)."""
    rows = []
    for env_id in ids:
        runs: dict[str, list[list[list[str]]]] = {"on": [], "off": []}
        applied: dict[str, set[bool]] = {"on": set(), "off": set()}
        for _ in range(processes):
            for setting in ("off", "on"):
                env = dict(os.environ, **{native_vector.MALLOC_TUNING_ENV: setting})
                out = subprocess.run([sys.executable, "-m", "sixdof.benchmarks.native_vector", "--ids", env_id, *argv,
                                      "--json"], env=env, capture_output=True, text=True, check=True).stdout
                result = json.loads(out.strip().splitlines()[-1])
                runs[setting].append(result["rows"])
                applied[setting].add(bool(result["tuned"]))
        for setting in ("on", "off"):
            # "on" where the child could not tune (a MALLOC_* variable set, no glibc) says so
            tuned = sorted(applied[setting])
            label = setting if tuned == [setting == "on"] else f"{setting} (tuned: {tuned})"
            for k, row in enumerate(runs[setting][0]):
                step_ms = statistics.median(float(r[k][3]) for r in runs[setting])
                mean_rate = statistics.median(float(r[k][-1].replace(",", "")) for r in runs[setting])
                rows.append([*row[:3], label, f"{step_ms:.3f}", fmt_rate(int(row[1]) / (step_ms * 1e-3)),
                             fmt_rate(mean_rate)])
    return rows


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--ids", default="QuadHover-v0,AUVDepth-v0,ROVStationKeep-v0")
    ap.add_argument("--sizes", default="1024,4096")
    ap.add_argument("--steps", type=int, default=200, help="timed steps per env (default 200)")
    ap.add_argument("--lanes", default="vector,off", help="native_lanes modes to compare (default vector,off)")
    ap.add_argument("--malloc", action="store_true", help="with and without the allocator tuning, in fresh processes")
    ap.add_argument("--json", action="store_true", help=argparse.SUPPRESS)  # rows as JSON (--malloc's processes)
    args = ap.parse_args(argv)
    sizes = [int(s) for s in args.sizes.split(",")]
    lanes = tuple(args.lanes.split(","))
    bad = [m for m in lanes if m not in native_vector.LANE_MODES]
    if bad:
        ap.error(f"--lanes: unknown mode {bad[0]!r} (choose from {', '.join(native_vector.LANE_MODES)})")
    if args.malloc:
        child = ["--sizes", args.sizes, "--steps", str(args.steps), "--lanes", args.lanes]
        rows = malloc_rows(args.ids.split(","), child)
        print(f"# make_vec(id, N, backend='native') step with the malloc tuning on / off, medians over {args.steps} "
              "steps of random actions, median of 2 processes each [ms]")
        print_table(["env id", "N", "lanes", "malloc tuning", "env.step", "steps/s", "steps/s, mean"], rows)
        return
    rows = split_rows(args.ids.split(","), sizes, args.steps, lanes)
    if args.json:
        print(json.dumps({"tuned": native_vector.tune_malloc(), "rows": rows}))
        return
    print(f"# make_vec(id, N, backend='native') step, medians over {args.steps} steps of random actions [ms]; "
          f"C batch runner threaded: {native_vector.RUNNER_THREADED}; malloc tuning: {native_vector.tune_malloc()}")
    print_table(HEADER, rows)


if __name__ == "__main__":
    main()

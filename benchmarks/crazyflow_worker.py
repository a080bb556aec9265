"""Crazyflow side of ``python -m sixdof.benchmarks.envs --compare crazyflow`` (runs in benchmarks/.crazyflow-venv).

Self-contained (imports crazyflow, JAX, numpy, gymnasium only; never sixdof). Answers one JSON line per command
read from stdin:  ``setup N`` (make the vector env, reset, first step; times), ``rate N MIN_TIME`` (env steps/s,
each step synchronised with ``jax.block_until_ready`` like sixdof's numpy outputs), ``count`` (jaxpr equations
and HLO instructions of the jitted simulation step of one env step, N=1), ``quit``.
``--compile-only`` times ``gym.make_vec`` + reset + first step once and exits (cold/warm compile runs).
"""

from __future__ import annotations

import json
import sys
import time
from typing import Any

ENV_ID = "DroneReachPos-v0"


def _make(n: int):
    import crazyflow  # noqa: F401  (registers the ids)
    import gymnasium as gym
    import jax
    import numpy as np

    t0 = time.perf_counter()
    env = gym.make_vec(ENV_ID, num_envs=n)
    t1 = time.perf_counter()
    env.reset(seed=0)
    space: Any = env.action_space  # a Box
    acts = np.random.default_rng(0).uniform(space.low, space.high, size=(8,) + space.shape).astype(np.float32)
    jax.block_until_ready(env.step(acts[0]))
    t2 = time.perf_counter()
    return env, acts, t1 - t0, t2 - t1


def _count(env) -> dict:
    import jax

    sim = env.unwrapped.sim
    k = int(env.unwrapped.n_substeps)
    jaxpr = jax.make_jaxpr(lambda d: sim._step(d, n_steps=k))(sim.data)
    hlo = sim._step.lower(sim.data, n_steps=k).as_text(dialect="hlo")
    return {"jaxpr_eqns": count_eqns(jaxpr.jaxpr), "hlo_instructions": count_hlo(hlo)}


def count_eqns(jaxpr) -> int:
    """Equations of a (closed) jaxpr including those of its sub-jaxprs (scan/cond/pjit bodies)."""
    jaxpr = getattr(jaxpr, "jaxpr", jaxpr)
    n = 0
    for eqn in jaxpr.eqns:
        n += 1
        for p in eqn.params.values():
            for sub in p if isinstance(p, (tuple, list)) else (p,):
                if hasattr(sub, "eqns") or hasattr(getattr(sub, "jaxpr", None), "eqns"):
                    n += count_eqns(sub)
    return n


def count_hlo(text: str) -> int:
    """Instructions in an HLO module's text (lines of the form ``name = type op(...)``)."""
    return sum(1 for line in text.splitlines() if " = " in line and not line.lstrip().startswith(("HloModule", "//")))


def main() -> None:
    import jax

    if "--compile-only" in sys.argv:
        _, _, make_s, step_s = _make(1)
        print(json.dumps({"make_s": make_s, "first_step_s": step_s, "jax": jax.__version__}), flush=True)
        return
    envs: dict[int, tuple] = {}
    for line in sys.stdin:
        cmd = line.split()
        if not cmd:
            continue
        if cmd[0] == "quit":
            break
        if cmd[0] == "setup":
            n = int(cmd[1])
            env, acts, make_s, step_s = _make(n)
            envs[n] = (env, acts, {"k": 0})
            out = {"n": n, "make_s": make_s, "first_step_s": step_s, "dt": 1.0 / float(env.unwrapped.freq),
                   "jax": jax.__version__}
        elif cmd[0] == "rate":
            n, min_time = int(cmd[1]), float(cmd[2])
            env, acts, i = envs[n]
            steps, t0 = 0, time.perf_counter()
            while True:
                jax.block_until_ready(env.step(acts[i["k"] % 8]))
                i["k"] += 1
                steps += 1
                dt = time.perf_counter() - t0
                if dt >= min_time:
                    break
            out = {"rate": steps * n / dt}
        elif cmd[0] == "count":
            out = _count(envs[1][0] if 1 in envs else _make(1)[0])
        else:
            out = {"error": f"unknown command {cmd!r}"}
        print(json.dumps(out), flush=True)


if __name__ == "__main__":
    main()

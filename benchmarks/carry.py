"""How the native vector env carries its state between steps, timed: the default against each alternative.

Run: ``python -m sixdof.benchmarks.envs --carry [--ids ...] [--sizes 64,4096]`` (or ``python -m
sixdof.benchmarks.carry``). For every id and N it builds, in one process, the vector env with its default
carry and with each alternative, then times them in interleaved rounds (medians of env steps/s):

- ``per-env params``: a copy of the parameters per sub-env in the carry, as with ``randomize=`` (the default
  without randomisation carries none and steps on the nominal parameters);
- ``packing flipped``: the shell state packed into one array per dtype where the default passes it as a
  pytree (N > ``SixDofVectorEnv.PACK_STATE_MAX_ENVS``), or the other way round.

Each variant traces and compiles its own step (the shared jit cache is cleared before each build).
"""

from __future__ import annotations

import argparse
import os
from collections.abc import Callable
from typing import Any, cast

import gymnasium as gym
import jax
import numpy as np

import sixdof  # noqa: F401
from sixdof.benchmarks.common import fmt_rate, interleaved_median_rates, print_table
from sixdof.envs import shell


def carry_stepper(env_id: str, n: int, **overrides: Any) -> Callable[[], int]:
    """``run()`` doing one step of a fresh ``make_vec(env_id, n)`` whose unwrapped env has ``overrides`` set
    (attributes read when its functions are first traced) before the first reset."""
    shell._JIT_CACHE.clear()  # a variant must not reuse another's traced functions
    venv = gym.make_vec(env_id, num_envs=n)
    for name, value in overrides.items():
        setattr(venv.unwrapped, name, value)
    venv.reset(seed=0)
    shape = cast(tuple[int, ...], venv.single_action_space.shape)  # a Box
    acts = np.random.default_rng(0).uniform(-1, 1, size=(8, n) + shape).astype(np.float32)
    venv.step(acts[0])
    count = {"k": 0}

    def run() -> int:
        venv.step(acts[count["k"] % 8])
        count["k"] += 1
        return n

    return run


def compare_carry(ids: list[str], sizes: list[int], repeats: int = 5, min_time: float = 0.3) -> None:
    print(f"# vector env steps/s by carry layout (interleaved, median of {repeats} rounds); {os.cpu_count()} CPUs, "
          f"jax {jax.__version__} on {jax.default_backend()}")
    rows = []
    for env_id in ids:
        for n in sizes:
            flip = 10**9 if n > shell.SixDofVectorEnv.PACK_STATE_MAX_ENVS else 0
            runs = {"default": carry_stepper(env_id, n), "per-env params": carry_stepper(env_id, n, _shared_params=False),
                    "packing flipped": carry_stepper(env_id, n, PACK_STATE_MAX_ENVS=flip)}
            med = interleaved_median_rates(runs, repeats, min_time)
            packed = "packed" if n <= shell.SixDofVectorEnv.PACK_STATE_MAX_ENVS else "pytree"
            rows.append([env_id, str(n), f"{fmt_rate(med['default'])} ({packed})",
                         f"{fmt_rate(med['per-env params'])} ({med['per-env params'] / med['default']:.2f}x)",
                         f"{fmt_rate(med['packing flipped'])} ({med['packing flipped'] / med['default']:.2f}x)"])
            print(f"  done {env_id} N={n}", flush=True)
    print_table(["env id", "N", "default (state)", "per-env params", "packing flipped"], rows)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--ids", default="QuadHover-v0,AUVDepth-v0,ROVStationKeep-v0")
    ap.add_argument("--sizes", default="64,4096")
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args(argv)
    compare_carry(args.ids.split(","), [int(s) for s in args.sizes.split(",")], repeats=3 if args.quick else 5)


if __name__ == "__main__":
    main()

"""Env steps per second for every registered id: the single ``gymnasium.make`` env on JAX, on ``backend="native"`` (the JAX
step compiled to C, :mod:`sixdof.envs.native`) and on numpy (the SB3 path, with
Gymnasium's default wrappers: TimeLimit, OrderEnforcing, PassiveEnvChecker) and the native JAX vector env
from ``gymnasium.make_vec`` at N = 1, 64, 1024, 4096, all effects on (sensor noise, actuator lag, disturbances).
All of them are built first and timed in 15 interleaved rounds of 0.15 s (medians), and the last column is the ratio
QuadHover-v0 / id at the largest N (the issue's goal: the AUV and ROV ids within 2x of the quad).

Run: ``python -m sixdof.benchmarks.envs [--quick] [--ids QuadHover-v0,...] [--sizes 1,64] [--graph | --graph-only]
[--compile] [--cpu-devices 2] [--integration] [--noise] [--xla-options] [--carry]``. ``--integration`` times each id with its
default integration and with ``sixdof.envs.registration.earlier_integration(id)`` side by side; ``--noise`` with
the default counter noise stream and with ``noise_stream="split"`` (:mod:`sixdof.envs.noise`); ``--xla-options``
the vector step compiled with ``sixdof.envs.compile_cache.vector_compiler_options()`` and with XLA's defaults; ``--carry`` times
the vector env's default carry against its alternatives (``benchmarks/carry.py``).

``--compare crazyflow`` instead compares QuadHover-v0 (the JAX vector env, and ``make_vec(..., backend="native")``,
the compiled C step looped over the batch on the CPU cores) with crazyflow 0.4.0's DroneReachPos-v0 (installed by the
benchmark into ``benchmarks/.crazyflow-venv``, its own venv: crazyflow needs another JAX; run as a subprocess,
see ``benchmarks/crazyflow_worker.py``) at N = 1, 1024, 4096 (``--sizes``): interleaved rounds, medians of env
steps/s, simulated seconds per wall second (steps/s x env dt) and the sixdof/crazyflow ratio; then the compile
time cold (empty persistent cache) and warm (cache filled) of make + reset + first step, in fresh processes,
and the jaxpr equation and HLO instruction counts of each jitted step (sixdof: the single env's step; crazyflow:
its simulation step of one env step).
``--graph`` adds a second table: the graph size of each id's jitted step, for the single env (``gym.make``) and the
native vector env at each N of ``--sizes`` (see ``benchmarks/graph_size.py``): jaxpr equations (recursive into
while/scan/cond/pjit bodies; top level in brackets), HLO instructions before XLA's optimisation and of the optimised
module, its fusions and kernels (static count of the kernels/thunks one call runs, a loop body counted once), and
its while loops, conditionals and custom calls (LAPACK ones in brackets). The counts reuse the compiles of the
timing run. ``--graph-only`` prints that table without timing anything (it compiles each step once).

Random actions are pre-drawn; the single env resets when an episode ends. Vector steps count N per call.
The physics substeps per env step are printed next to each id. JAX runs in its default precision (float32
unless JAX_ENABLE_X64=1 is set).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
from collections.abc import Callable
from functools import partial
from pathlib import Path
from typing import IO, Any, cast

import gymnasium as gym
import jax
import numpy as np

import sixdof  # noqa: F401
from sixdof.benchmarks.common import fmt_rate, interleaved_median_rates, median_rate, print_table
from sixdof.envs.registration import ENV_IDS


def single_stepper(env_id: str, backend: str = "auto", **kwargs: Any) -> Callable[[], int]:
    """``run()`` stepping a fresh ``gym.make`` env 100 times (pre-drawn random actions, reset at episode end)."""
    env = gym.make(env_id, backend=backend, **kwargs)
    env.reset(seed=0)
    shape = cast(tuple[int, ...], env.action_space.shape)  # a Box
    acts = np.random.default_rng(0).uniform(-1, 1, size=(1000,) + shape).astype(np.float32)
    env.step(acts[0])
    i = {"k": 0}

    def run():
        for _ in range(100):
            _, _, term, trunc, _ = env.step(acts[i["k"] % 1000])
            i["k"] += 1
            if term or trunc:
                env.reset()
        return 100

    return run


def vector_stepper(env_id: str, n: int, num_shards: int | None = None, **kwargs: Any) -> tuple[Callable[[], int], Any]:
    """(``run()`` doing one step of a fresh ``make_vec`` env of ``n`` sub-envs, the env)."""
    venv = gym.make_vec(env_id, num_envs=n, num_shards=num_shards, **kwargs)
    venv.reset(seed=0)
    shape = cast(tuple[int, ...], venv.single_action_space.shape)  # a Box
    acts = np.random.default_rng(0).uniform(-1, 1, size=(8, n) + shape).astype(np.float32)
    venv.step(acts[0])
    i = {"k": 0}

    def run():
        venv.step(acts[i["k"] % 8])
        i["k"] += 1
        return n

    return run, venv


def compare_integration(ids: list[str], sizes: list[int], repeats: int, min_time: float) -> None:
    """Steps/s of each id with the default integration and with ``earlier_integration(id)`` (the end-of-substep
    actuator hold and the earlier substep counts): both envs built first, then timed in interleaved rounds."""
    from sixdof.envs.registration import earlier_integration

    def labels(env_id: str) -> tuple[str, str]:
        new_sub = cast(Any, gym.make(env_id).unwrapped).task.default_params().substeps
        return f"stages, {new_sub}", f"end, {earlier_integration(env_id)['substeps']}"

    compare_options(ids, sizes, repeats, min_time, "integration", "sampling, substeps", earlier_integration, labels,
                    numpy=True)


def compare_noise(ids: list[str], sizes: list[int], repeats: int, min_time: float) -> None:
    """Steps/s of each id's JAX envs with the default counter noise stream and with ``noise_stream="split"``
    (:mod:`sixdof.envs.noise`), interleaved."""
    compare_options(ids, sizes, repeats, min_time, "noise stream", "noise stream",
                    lambda env_id: {"noise_stream": "split"}, lambda env_id: ("counter", "split"), numpy=False)


def compare_xla_options(ids: list[str], sizes: list[int], repeats: int, min_time: float) -> None:
    """Steps/s of each id's vector env with its step compiled with ``compile_cache.vector_compiler_options()`` (the
    default) and with XLA's own defaults (the same step function re-jitted without options), interleaved."""
    from sixdof.envs.compile_cache import vector_compiler_options

    print(f"# vector env steps/s, step compiled with {vector_compiler_options() or 'no options'} vs XLA's defaults "
          f"(interleaved, median of {repeats} rounds); {os.cpu_count()} CPUs, jax {jax.__version__} on "
          f"{jax.default_backend()}, x64={cast(Any, jax.config).jax_enable_x64}")
    rows = []
    for env_id in ids:
        row_new, row_old, row_ratio = [env_id, "sixdof's"], ["", "XLA defaults"], ["", "ratio"]
        for n in sizes:
            run_new, venv_new = vector_stepper(env_id, n)
            run_old, venv_old = vector_stepper(env_id, n)
            env = cast(Any, venv_old.unwrapped)
            env._packed_step_fn = jax.jit(env._packed_step().__wrapped__)  # this env only; kept until a reset
            run_old()
            for row, cell in zip((row_new, row_old, row_ratio), _time_pair((run_new, venv_new), (run_old, venv_old),
                                                                            repeats, min_time)):
                row.append(cell)
        rows += [row_new, row_old, row_ratio]
        print(f"  done {env_id}", flush=True)
    print_table(["env id", "compile options"] + [f"make_vec N={n}" for n in sizes], rows)


def _time_pair(new: tuple[Callable[[], int], Any], old: tuple[Callable[[], int], Any], repeats: int,
               min_time: float) -> tuple[str, str, str]:
    """The cells (new steps/s, old steps/s, ratio) of two ``(run, env or None)`` timed in interleaved rounds;
    the envs are closed after."""
    med = interleaved_median_rates({"new": new[0], "old": old[0]}, repeats, min_time)
    for _, env in (new, old):
        if env is not None:
            env.close()
    return fmt_rate(med["new"]), fmt_rate(med["old"]), f"{med['new'] / med['old']:.2f}x"


def compare_options(ids: list[str], sizes: list[int], repeats: int, min_time: float, what: str, column: str,
                    old_kwargs: Callable[[str], dict], labels: Callable[[str], tuple[str, str]], numpy: bool) -> None:
    """Steps/s of each id's envs built with their defaults ("new") and with ``old_kwargs(id)`` ("old"), per
    column (single envs, the vector env at each N): both built first, then timed in interleaved rounds."""
    print(f"# env steps/s, default {what} vs the earlier one (interleaved, median of {repeats} rounds); "
          f"{os.cpu_count()} CPUs, jax {jax.__version__} on {jax.default_backend()}, "
          f"x64={cast(Any, jax.config).jax_enable_x64}")
    rows = []
    cols: list[tuple[str, Callable[[dict], tuple[Callable[[], int], Any]]]] = []
    for env_id in ids:
        old = old_kwargs(env_id)
        cols = [("single (numpy)", lambda kw: (single_stepper(env_id, "numpy", **kw), None))] if numpy else []
        cols += [("single (JAX)", lambda kw: (single_stepper(env_id, "jax", **kw), None))]
        cols += [(f"make_vec N={n}", partial(lambda n, kw: vector_stepper(env_id, n, **kw), n)) for n in sizes]
        new_label, old_label = labels(env_id)
        row_new, row_old, row_ratio = [env_id, new_label], ["", old_label], ["", "ratio"]
        for _, make in cols:
            for row, cell in zip((row_new, row_old, row_ratio), _time_pair(make({}), make(old), repeats, min_time)):
                row.append(cell)
        rows += [row_new, row_old, row_ratio]
        print(f"  done {env_id}", flush=True)
    print_table(["env id", column] + [c[0] for c in cols], rows)


def graph_rows(env_id: str, sizes: list[int]) -> list[list[str]]:
    """Rows of the ``--graph`` table for one id: its single env's jitted step, then the vector step at each N.

    Uses the shells' jitted step functions as the envs call them (``SixDofEnv._step_fn(key, flat, action)``,
    ``SixDofVectorEnv._packed_step()(keys, packed_state, needs_reset, actions, packed_params, limit)``), with the same argument types."""
    import jax.numpy as jnp

    from sixdof.benchmarks.graph_size import graph_size

    def row(label: str, g: dict) -> list[str]:
        return [env_id, label, f"{g['jaxpr_eqns']:,} ({g['jaxpr_top']:,})", f"{g['hlo_lowered']:,}",
                f"{g['hlo_instructions']:,}", f"{g['fusions']:,}", f"{g['kernels']:,}", str(g["while_loops"]),
                str(g["conditionals"]), f"{g['custom_calls']} ({g['lapack_calls']})"]

    env: Any = gym.make(env_id, backend="jax").unwrapped  # the XLA-jitted step
    env.reset(seed=0)
    rows = []
    if getattr(env, "_step_fn", None) is not None:  # JAX backend
        a = np.zeros(env.action_space.shape, np.float64)  # what check_action hands the jitted step
        rows.append(row("single", graph_size(env._step_fn, env._key, env._flat, a)))
    env.close()
    for n in sizes:
        venv: Any = gym.make_vec(env_id, num_envs=n).unwrapped
        venv.reset(seed=0)
        acts = jnp.asarray(np.zeros((n,) + venv.single_action_space.shape, np.float64))
        rows.append(row(f"vec N={n}", graph_size(venv._packed_step(), venv._keys, venv._packed_state, venv._needs_reset,
                                                 acts, venv._params_packed, venv._limit_operand())))
        venv.close()
    return rows


GRAPH_HEADER = ["env id", "step", "jaxpr eqns (top)", "HLO lowered", "HLO optimised", "fusions", "kernels",
                "while", "cond", "custom (LAPACK)"]


# --------------------------------------------------------------------------------------------------
# --compare crazyflow
# --------------------------------------------------------------------------------------------------

CRAZYFLOW = "crazyflow==0.4.0"
CF_VENV = Path(__file__).resolve().parent / ".crazyflow-venv"
CF_WORKER = Path(__file__).resolve().parent / "crazyflow_worker.py"


def crazyflow_python() -> Path | None:
    """The venv's python with crazyflow installed (created and installed on first use); None if that fails."""
    py = CF_VENV / "bin" / "python"
    ok = py.exists() and subprocess.run([str(py), "-c", "import crazyflow"], capture_output=True).returncode == 0
    if ok:
        return py
    print(f"# installing {CRAZYFLOW} into {CF_VENV} (once; needs PyPI)", flush=True)
    try:
        if not py.exists():
            subprocess.run([sys.executable, "-m", "venv", str(CF_VENV)], check=True)
        with open(CF_VENV / "install.log", "w") as log:
            subprocess.run([str(py), "-m", "pip", "install", CRAZYFLOW], check=True, timeout=1800, stdout=log,
                           stderr=subprocess.STDOUT)
    except (subprocess.CalledProcessError, subprocess.TimeoutExpired, OSError) as e:
        print(f"# could not install {CRAZYFLOW} ({e}; log: {CF_VENV / 'install.log'}); skipping the comparison",
              flush=True)
        return None
    return py


class _Worker:
    def __init__(self, py: Path):
        env = {**os.environ, "JAX_PLATFORMS": os.environ.get("JAX_PLATFORMS", "cpu")}
        self.p = subprocess.Popen([str(py), str(CF_WORKER)], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                  stderr=subprocess.DEVNULL, text=True, env=env)

    def ask(self, line: str) -> dict:
        stdin, stdout = cast(IO[str], self.p.stdin), cast(IO[str], self.p.stdout)  # both PIPEs
        stdin.write(line + "\n")
        stdin.flush()
        while True:  # crazyflow's imports print notes of their own on stdout
            line = stdout.readline()
            if not line:
                raise RuntimeError("the crazyflow worker exited")
            if line.startswith("{"):
                break
        out = json.loads(line)
        if "error" in out:
            raise RuntimeError(out["error"])
        return out

    def close(self) -> None:
        try:
            stdin = cast(IO[str], self.p.stdin)  # a PIPE
            stdin.write("quit\n")
            stdin.close()
            self.p.wait(timeout=60)
        except (BrokenPipeError, OSError, subprocess.TimeoutExpired):
            self.p.kill()


def _sixdof_compile_once(cache_dir: str, vector: bool, env_id: str = "QuadHover-v0", num_envs: int = 1,
                         backend: str = "auto") -> float:
    make = f"gym.make_vec({env_id!r}, num_envs={int(num_envs)})" if vector else f"gym.make({env_id!r}, backend={backend!r})"
    code = ("import time, gymnasium as gym, numpy as np, sixdof; "
            f"t1 = time.perf_counter(); e = {make}; e.reset(seed=0); e.step(np.zeros(e.action_space.shape, np.float32)); "
            "print(time.perf_counter() - t1)")
    env = {k: v for k, v in os.environ.items() if k != "JAX_COMPILATION_CACHE_DIR"}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         env={**env, "SIXDOF_JAX_CACHE": cache_dir})
    return float(out.stdout.strip().splitlines()[-1])


def _crazyflow_compile_once(py: Path, cache_dir: str) -> float:
    env = {**os.environ, "JAX_COMPILATION_CACHE_DIR": cache_dir, "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS": "0.5",
           "JAX_PLATFORMS": os.environ.get("JAX_PLATFORMS", "cpu")}
    out = subprocess.run([str(py), str(CF_WORKER), "--compile-only"], capture_output=True, text=True, check=True, env=env)
    r = json.loads([ln for ln in out.stdout.splitlines() if ln.startswith("{")][-1])
    return r["make_s"] + r["first_step_s"]


def _sixdof_counts() -> dict:
    from sixdof.benchmarks.crazyflow_worker import count_eqns, count_hlo

    env: Any = gym.make("QuadHover-v0", backend="jax").unwrapped  # its private jitted step
    env.reset(seed=0)
    a = np.zeros(env.action_space.shape, np.float64)
    args = (env._key, env._flat, jax.numpy.asarray(a))
    return {"jaxpr_eqns": count_eqns(jax.make_jaxpr(env._step_fn)(*args)),
            "hlo_instructions": count_hlo(env._step_fn.lower(*args).as_text(dialect="hlo"))}


def compare_crazyflow(sizes: list[int], repeats: int, min_time: float) -> None:
    py = crazyflow_python()
    if py is None:
        return
    worker = _Worker(py)
    dt_sixdof = float(cast(Any, gym.make("QuadHover-v0").unwrapped).params.dt)
    rows = []
    native_lanes = "-"
    try:
        for n in sizes:
            cf_setup = worker.ask(f"setup {n}")
            venv = gym.make_vec("QuadHover-v0", num_envs=n, num_shards=1)
            venv.reset(seed=0)
            shape = cast(tuple[int, ...], venv.single_action_space.shape)  # a Box
            acts = np.random.default_rng(0).uniform(-1, 1, size=(8, n) + shape).astype(np.float32)
            venv.step(acts[0])
            i = {"k": 0}

            def run():
                venv.step(acts[i["k"] % 8])
                i["k"] += 1
                return n

            shards = len(jax.local_devices())
            sharded = None
            if shards > 1 and n % shards == 0:
                sharded = gym.make_vec("QuadHover-v0", num_envs=n, num_shards=shards)
                sharded.reset(seed=0)
                sharded.step(acts[0])

            def run_sharded():
                sharded.step(acts[i["k"] % 8])
                i["k"] += 1
                return n

            run_native, native_venv = vector_stepper("QuadHover-v0", n, backend="native")
            native_lanes = cast(Any, native_venv.unwrapped).native_lanes

            ours, ours_sh, theirs, ours_native = [], [], [], []
            for r in range(repeats):  # interleaved rounds, alternating who goes first
                order = (0, 3, 1, 2) if r % 2 == 0 else (2, 1, 3, 0)
                for who in order:
                    if who == 3:
                        ours_native.append(median_rate(run_native, 1, min_time))
                    elif who == 0:
                        ours.append(median_rate(run, 1, min_time))
                    elif who == 1 and sharded is not None:
                        ours_sh.append(median_rate(run_sharded, 1, min_time))
                    elif who == 2:
                        theirs.append(worker.ask(f"rate {n} {min_time}")["rate"])
            venv.close()
            native_venv.close()
            a, b = float(np.median(ours)), float(np.median(theirs))
            c_nat = float(np.median(ours_native))
            sim = lambda x: f"{x:,.0f}" if x >= 100 else f"{x:.2f}"
            row = [f"N={n}", fmt_rate(a), fmt_rate(b), sim(a * dt_sixdof), sim(b * cf_setup["dt"]),
                   f"{a / b:.2f}", f"{a * dt_sixdof / (b * cf_setup['dt']):.2f}",
                   fmt_rate(c_nat), f"{c_nat / b:.2f}", f"{c_nat * dt_sixdof / (b * cf_setup['dt']):.2f}"]
            if shards > 1:
                c = float(np.median(ours_sh)) if ours_sh else float("nan")
                row += [fmt_rate(c) if ours_sh else "-", f"{c / b:.2f}" if ours_sh else "-",
                        f"{c * dt_sixdof / (b * cf_setup['dt']):.2f}" if ours_sh else "-"]
                if sharded is not None:
                    sharded.close()
            rows.append(row)
            print(f"  done N={n}", flush=True)
        cf_counts = worker.ask("count")
    finally:
        worker.close()
    print(f"# QuadHover-v0 (sixdof, dt {dt_sixdof} s) vs DroneReachPos-v0 ({CRAZYFLOW}, jax {cf_setup['jax']}, "
          f"dt {cf_setup['dt']} s); medians of {repeats} interleaved rounds; crazyflow steps block_until_ready; "
          f"sixdof native: native_lanes={native_lanes!r}")
    header = ["N", "sixdof steps/s", "crazyflow steps/s", "sixdof sim s/s", "crazyflow sim s/s", "ratio steps/s",
              "ratio sim s/s", "sixdof native steps/s", "ratio native steps/s", "ratio native sim s/s"]
    if len(jax.local_devices()) > 1:
        d = len(jax.local_devices())
        header += [f"sixdof {d} shards steps/s", f"ratio {d} shards steps/s", f"ratio {d} shards sim s/s"]
    print_table(header, rows)
    crows = []
    single = _cold_warm(_sixdof_compile_once, vector=False)
    native = _cold_warm(_sixdof_compile_once, vector=False, backend="native")
    vec = _cold_warm(_sixdof_compile_once, vector=True)
    cf = _cold_warm(partial(_crazyflow_compile_once, py))
    counts = _sixdof_counts()
    crows.append(["QuadHover-v0 (gym.make)", f"{single[0]:.1f}", f"{single[1]:.1f}", str(counts["jaxpr_eqns"]),
                  str(counts["hlo_instructions"])])
    crows.append(["QuadHover-v0 (gym.make, backend='native')", f"{native[0]:.1f}", f"{native[1]:.1f}", "", ""])
    crows.append(["QuadHover-v0 (make_vec N=1)", f"{vec[0]:.1f}", f"{vec[1]:.1f}", "", ""])
    crows.append(["DroneReachPos-v0 (make_vec N=1)", f"{cf[0]:.1f}", f"{cf[1]:.1f}", str(cf_counts["jaxpr_eqns"]),
                  str(cf_counts["hlo_instructions"])])
    print("# make + reset + first step in a fresh process [s]: cold = empty persistent compile cache, warm = filled; "
          "jaxpr/HLO of the jitted step (HLO before XLA optimisation)")
    print_table(["id", "compile cold s", "compile warm s", "jaxpr eqns", "HLO instructions"], crows)


def _cold_warm(compile_once: Callable[..., float], **kwargs: Any) -> list[float]:
    """``compile_once(cache_dir, **kwargs)`` twice on one new, empty cache directory: [cold s, warm s]."""
    with tempfile.TemporaryDirectory() as cache_dir:
        return [compile_once(cache_dir, **kwargs) for _ in range(2)]


def print_compile_table(ids: list[str], big: int = 4096) -> None:
    """make + reset + first step of every id in fresh processes: cold (empty persistent cache), then warm; the
    single env, make_vec(id, 1) and make_vec(id, big) (a training batch: its reset draws ``big`` seeded keys); and
    ``backend="numpy"`` (no compile, and no JAX import: what a numpy-only process pays)."""
    rows = []
    for env_id in ids:
        single = _cold_warm(_sixdof_compile_once, vector=False, env_id=env_id)
        native = _cold_warm(_sixdof_compile_once, vector=False, env_id=env_id, backend="native")
        vec = _cold_warm(_sixdof_compile_once, vector=True, env_id=env_id)
        large = _cold_warm(_sixdof_compile_once, vector=True, env_id=env_id, num_envs=big)
        numpy_s = _sixdof_compile_once("off", vector=False, env_id=env_id, backend="numpy")  # compiles nothing
        rows.append([env_id] + [f"{t:.1f}" for t in single + native + vec + large] + [f"{numpy_s:.2f}"])
        print(f"  compiled {env_id}", flush=True)
    print("# make + reset + first step in a fresh process [s]: cold = empty persistent compile cache, warm = filled")
    print_table(["env id", "gym.make cold s", "gym.make warm s", "native cold s", "native warm s", "make_vec N=1 cold s", "make_vec N=1 warm s",
                 f"make_vec N={big} cold s", f"make_vec N={big} warm s", "numpy s"], rows)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--ids", default=",".join(ENV_IDS))
    ap.add_argument("--sizes", default=None)
    ap.add_argument("--compare", choices=["crazyflow"], default=None)
    ap.add_argument("--graph", action="store_true", help="also print the graph size of every jitted step")
    ap.add_argument("--graph-only", action="store_true", help="print only the graph-size table (no timing)")
    ap.add_argument("--compile", action="store_true", help="also print every id's compile time, cold and warm cache")
    ap.add_argument("--compile-only", action="store_true", help="print only the compile-time table (no step rates)")
    ap.add_argument("--integration", action="store_true",
                    help="compare each id's default integration with earlier_integration(id) (steps/s, interleaved)")
    ap.add_argument("--noise", action="store_true",
                    help="compare each id's default counter noise stream with noise_stream='split' (steps/s, interleaved)")
    ap.add_argument("--xla-options", action="store_true",
                    help="compare the vector step compiled with sixdof's XLA options and with XLA's defaults")
    ap.add_argument("--carry", action="store_true",
                    help="compare the vector env's carry layouts (benchmarks/carry.py; default --sizes 64,4096)")
    ap.add_argument("--cpu-devices", type=int, default=1,
                    help="CPU devices JAX exposes (sixdof.envs.sharding.use_cpu_devices): with 2 the vector envs "
                         "split their batch over both cores; the crazyflow comparison then adds a sharded column")
    args = ap.parse_args(argv)
    if args.cpu_devices != 1:
        from sixdof.envs.sharding import use_cpu_devices

        use_cpu_devices(args.cpu_devices)
    if args.compare == "crazyflow":
        sizes = [int(s) for s in (args.sizes or "1,1024,4096").split(",")]
        compare_crazyflow(sizes, repeats=3 if args.quick else 5, min_time=0.2 if args.quick else 0.5)
        return
    if args.carry:
        from sixdof.benchmarks.carry import compare_carry

        compare_carry(args.ids.split(",") if args.ids != ",".join(ENV_IDS) else ["QuadHover-v0", "AUVDepth-v0",
                      "ROVStationKeep-v0"], [int(s) for s in (args.sizes or "64,4096").split(",")],
                      repeats=3 if args.quick else 5)
        return
    args.sizes = args.sizes or "1,64,1024,4096"
    repeats = 1 if args.quick else 5
    min_time = 0.1 if args.quick else 0.5
    sizes = [int(s) for s in args.sizes.split(",")]
    if args.graph_only:
        print_graph(args.ids.split(","), sizes)
        return
    if args.compile_only:
        print_compile_table(args.ids.split(","))
        return
    if args.integration:
        compare_integration(args.ids.split(","), sizes, repeats=3 if args.quick else 5, min_time=min_time)
        return
    if args.xla_options:
        compare_xla_options(args.ids.split(","), sizes, repeats=3 if args.quick else 15, min_time=0.1 if args.quick else 0.15)
        return
    if args.noise:  # many short rounds, as the main table
        compare_noise(args.ids.split(","), sizes, repeats=3 if args.quick else 15, min_time=0.1 if args.quick else 0.15)
        return
    # many short rounds rather than a few long ones: the machine's load drifts over seconds, and finer
    # interleaving spreads a drift over all rows (the same total time as 5 rounds of 0.5 s)
    print_rate_table(args.ids.split(","), sizes, 1 if args.quick else 15, 0.1 if args.quick else 0.15)
    if args.compile:
        print_compile_table(args.ids.split(","))
    if args.graph:
        print_graph(args.ids.split(","), sizes)


REFERENCE_ID = "QuadHover-v0"


def print_rate_table(ids: list[str], sizes: list[int], repeats: int, min_time: float) -> None:
    """The main table: every id's single env (JAX, numpy) and native vector env at each N, all built first and
    then timed in interleaved rounds (medians), with the ratio ``REFERENCE_ID / id`` at the largest N when the
    reference id is among ``ids`` (the goal: the AUV and ROV ids within 2x of the quad)."""
    print(f"# env steps/s (median of {repeats} interleaved rounds); {platform.machine()}, {os.cpu_count()} CPUs, "
          f"jax {jax.__version__} on {jax.default_backend()} ({len(jax.local_devices())} device(s); vector envs "
          f"unsharded), x64={cast(Any, jax.config).jax_enable_x64}")
    runs: dict[Any, Callable[[], int]] = {}
    venvs = []
    for env_id in ids:
        runs[(env_id, "jax")] = single_stepper(env_id, "jax")
        runs[(env_id, "native")] = single_stepper(env_id, "native")
        runs[(env_id, "numpy")] = single_stepper(env_id, "numpy")
        for n in sizes:
            runs[(env_id, n)], venv = vector_stepper(env_id, n)
            venvs.append(venv)
        runs[(env_id, "native", max(sizes))], venv = vector_stepper(env_id, max(sizes), backend="native")
        venvs.append(venv)
        print(f"  built {env_id}", flush=True)
    rate = interleaved_median_rates(runs, repeats, min_time)
    for venv in venvs:
        venv.close()
    big = max(sizes)
    ratio = REFERENCE_ID in ids
    rows = []
    for env_id in ids:
        task = cast(Any, gym.make(env_id).unwrapped).task
        p = task.default_params()
        sub = getattr(p, "substeps", "?")
        dt = getattr(p, "dt", getattr(task, "dt", "?"))
        row = [env_id, f"{dt} s / {sub}", fmt_rate(rate[(env_id, "jax")]), fmt_rate(rate[(env_id, "native")]),
               fmt_rate(rate[(env_id, "numpy")])]
        row += [fmt_rate(rate[(env_id, n)]) for n in sizes] + [fmt_rate(rate[(env_id, "native", big)])]
        if ratio:
            row.append(f"{rate[(REFERENCE_ID, big)] / rate[(env_id, big)]:.2f}x")
            row.append(f"{rate[(REFERENCE_ID, 'native', big)] / rate[(env_id, 'native', big)]:.2f}x")
        rows.append(row)
    print_table(["env id", "dt / substeps", "single make (JAX)", "single make (native)", "single make (numpy)"]
                + [f"make_vec N={n}" for n in sizes] + [f"make_vec native N={big}"]
                + ([f"{REFERENCE_ID} / id at N={big}", f"{REFERENCE_ID} / id, native N={big}"] if ratio else []), rows)


def print_graph(ids: list[str], sizes: list[int]) -> None:
    print(f"# graph size of the jitted step (jax {jax.__version__} on {jax.default_backend()}, "
          f"x64={getattr(jax.config, 'jax_enable_x64')}; benchmarks/graph_size.py)")  # noqa: B009
    rows = []
    for env_id in ids:
        rows += graph_rows(env_id, sizes)
    print_table(GRAPH_HEADER, rows)


if __name__ == "__main__":
    main()

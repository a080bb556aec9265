"""Test configuration: float64 JAX so numpy/JAX parity can be checked to 1e-9."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

os.environ.setdefault("JAX_ENABLE_X64", "1")
os.environ.setdefault("JAX_PLATFORMS", "cpu")
os.environ.setdefault("MPLBACKEND", "Agg")
# The suite is dominated by XLA compiles of small graphs (cold cache: ~17 min on the 2-core machine with XLA's
# defaults). Two XLA CPU flags make those compiles faster. Measured on make_vec(id, 8) steps (x64, cache off):
# LLVM -O1 instead of -O3, compile 4.7 -> 4.0 s (QuadHover) and 7.3 -> 5.3 s (AUVDepth); then the legacy fusion
# emitters (--xla_cpu_use_fusion_emitters=false), 3.7 -> 2.5 s (QuadHover), 4.5 -> 3.3 s (ROVStationKeep),
# 5.1 -> 3.4 s (AUVDepth). LLVM -O0 instead of -O1 then: gym.make + make_vec(id, 8) + a first step of QuadHover
# and AUVDepth 35.4 -> 22.0 s (x64, cache off), the whole suite with an empty cache 959 -> 805 s (one run each,
# ``-n 2``), although -O0 runs a quad vector step at N = 256 at half the speed (125k against 243k steps/s), which
# the long PPO test pays back in part (93 -> 108 s). Results stay within every test's tolerance (the pinned
# trajectories included). Users get XLA's defaults: the legacy emitters ran the N = 4096 steps 4-22 % slower,
# so these flags are for tests only.
# Test processes and the CLI subprocesses they start inherit the flags; a flag the user set is kept.
for _flag in ("--xla_backend_optimization_level=0", "--xla_cpu_use_fusion_emitters=false"):
    if _flag.split("=")[0] not in os.environ.get("XLA_FLAGS", ""):
        os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " " + _flag).strip()

try:
    import jax

    jax.config.update("jax_enable_x64", True)
    # share compiled env steps between pytest-xdist workers, runs and the CLI subprocesses the tests start: the
    # same persistent cache users get (sixdof.envs.shell.compile_cache_dir: $SIXDOF_JAX_CACHE, default
    # ~/.cache/sixdof/jax). Cold (empty cache) the suite takes about 3x longer on the 2-core machine.
    from sixdof.envs.shell import enable_compile_cache

    enable_compile_cache()
except ImportError:  # pragma: no cover
    pass

DATA_DIR = Path(__file__).resolve().parents[1].parent / "shared" / "data"


@pytest.fixture(scope="session")
def data_dir() -> Path:
    """../shared/data relative to the project root; tests needing it skip when it is absent."""
    if not DATA_DIR.is_dir():
        pytest.skip(f"measured data not found at {DATA_DIR}")
    return DATA_DIR


# The slowest tests (30-130 s each on the 2-core machine, measured with --durations) run first, so that with
# ``-n 2 --dist worksteal`` the idle worker ends the run by taking short tests, not by waiting on a long one.
_SLOW_FIRST = (
    "test_ppo_jax.py::test_learns_to_hover_from_scratch",
    "test_sweep.py::test_two_trial_sweep_on_local_ray",
    "test_marine_independent_plant.py",
    "test_ppo_jax_success.py",
    "test_train_eval.py",
    "test_identify_real.py",
    "test_sharding.py",
    "test_shell_speed.py",
    "test_ppo_jax.py",
    "test_sb3_recipe.py",
    "test_benchmark_table.py",
)


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    def rank(item: pytest.Item) -> int:
        return next((i for i, s in enumerate(_SLOW_FIRST) if s in item.nodeid), len(_SLOW_FIRST))

    items.sort(key=rank)  # stable: the order within each group is kept

"""Test configuration: float64 JAX so numpy/JAX parity can be checked to 1e-9."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

os.environ.setdefault("JAX_ENABLE_X64", "1")
os.environ.setdefault("JAX_PLATFORMS", "cpu")
os.environ.setdefault("MPLBACKEND", "Agg")
# The suite is dominated by XLA compiles of small graphs (cold cache: ~17 min on the 2-core machine at LLVM's
# default -O3). LLVM -O1 compiles the env steps 1.4-1.7x faster and ran them at the same speed within this VM's
# noise (make_vec(id, 4096): interleaved rounds); the results stay within every test's tolerance (the pinned
# trajectories included). Test processes and the CLI subprocesses they start inherit it; users get XLA's default.
if "xla_backend_optimization_level" not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " --xla_backend_optimization_level=1").strip()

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

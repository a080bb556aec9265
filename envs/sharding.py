"""Splitting a native vector env's batch over several devices: both cores of a CPU, or several GPUs.

XLA runs a jitted computation on one device, and on a CPU one device executes its kernels on one core: the
vector env's step (a few hundred small fused kernels over the batch) used one core of this project's 2-core
machine. With ``num_shards = d`` the batch is split into d equal shards (``jax.shard_map`` over a 1-D mesh of
d devices) and every shard runs the whole step, autoreset included, on its own device, with no communication
between shards. Measured on the 2-core CPU it does not pay (two host devices: 0.27x-0.64x of one), so it is
opt-in (``num_shards=None`` means 1). Each sub-env keeps its own key stream, so the result equals the unsharded env's (to float
rounding of a different fusion; float64: exact in the tests).

JAX shows one CPU device unless told otherwise before its backend starts: call :func:`use_cpu_devices` (or
set ``jax.config.update("jax_num_cpu_devices", n)`` / ``XLA_FLAGS=--xla_force_host_platform_device_count=n``)
before the first JAX computation. Several GPUs are found as they are.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Callable

import numpy as np

from sixdof.dynamics.backend import HAS_JAX, DeferredModule

if TYPE_CHECKING:
    import jax
else:
    jax = DeferredModule("jax", __name__, "jax")

__all__ = ["use_cpu_devices", "resolve_shards", "batch_mesh", "batch_sharding", "shard_batched"]

BATCH_AXIS = "env"


def use_cpu_devices(n: int) -> None:
    """Make JAX expose ``n`` CPU devices (one per core to use), before its backend starts.

    Raises ValueError for n < 1 and RuntimeError when the backend already runs with another count (JAX
    fixes the device count when it starts; call this first, e.g. at the top of a training script).
    """
    if not HAS_JAX:
        raise ImportError("sharding needs JAX: pip install 'sixdof[jax]'")
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"the number of CPU devices must be an int >= 1, got {n!r}")
    from jax._src import xla_bridge

    if xla_bridge.backends_are_initialized():
        have = len(jax.devices("cpu"))
        if have != n:
            raise RuntimeError(f"JAX already started with {have} CPU device(s); call use_cpu_devices({n}) before "
                               "the first JAX computation (or set XLA_FLAGS=--xla_force_host_platform_device_count)")
        return
    jax.config.update("jax_num_cpu_devices", int(n))


def resolve_shards(num_envs: int, num_shards: int | None) -> int:
    """The number of shards for a batch of ``num_envs``: ``num_shards`` checked; None = 1 (sharding is opt-in:
    on this project's 2-core CPU two host devices ran the QuadHover vector env at 0.27x (N = 1024) and 0.64x
    (N = 4096) of one, ``python -m sixdof.benchmarks.envs --compare crazyflow --cpu-devices 2``; on several
    GPUs it is unmeasured)."""
    devices = len(jax.local_devices())
    if num_shards is None:
        return 1
    if isinstance(num_shards, bool) or not isinstance(num_shards, (int, np.integer)) or num_shards < 1:
        raise ValueError(f"num_shards must be an int >= 1, got {num_shards!r}")
    if num_shards > devices:
        raise ValueError(f"num_shards={num_shards} but JAX has {devices} local device(s) "
                         f"({jax.default_backend()}); on a CPU call sixdof.envs.sharding.use_cpu_devices(n) first")
    if num_envs % num_shards:
        raise ValueError(f"num_envs={num_envs} is not divisible by num_shards={num_shards}")
    return int(num_shards)


def batch_mesh(num_shards: int) -> Any:
    """A 1-D mesh (axis ``"env"``) of the first ``num_shards`` local devices."""
    from jax.sharding import Mesh

    return Mesh(np.array(jax.local_devices()[:num_shards]), (BATCH_AXIS,))


def batch_sharding(mesh: Any) -> Any:
    """Leading axis split over the mesh (a batch of sub-envs)."""
    from jax.sharding import NamedSharding, PartitionSpec

    return NamedSharding(mesh, PartitionSpec(BATCH_AXIS))


def shard_batched(fn: Callable, mesh: Any, batched_in: tuple[bool, ...], num_out: int) -> Callable:
    """``fn`` run per shard: arguments flagged in ``batched_in`` (and all ``num_out`` outputs, pytrees with the
    sub-env axis first) are split along their leading axis, the others are replicated. No collectives: each
    shard computes exactly what ``fn`` computes for its sub-envs."""
    from jax.sharding import PartitionSpec

    spec_b, spec_r = PartitionSpec(BATCH_AXIS), PartitionSpec()
    in_specs = tuple(spec_b if b else spec_r for b in batched_in)
    out_specs = tuple(spec_b for _ in range(num_out))
    return jax.shard_map(fn, mesh=mesh, in_specs=in_specs, out_specs=out_specs, check_vma=False)

"""JAX's persistent compilation cache for sixdof's jitted shells, and the vector step's XLA options.

The first JAX shell of a process turns on JAX's persistent compilation cache (:func:`enable_compile_cache`), so
a task's jitted reset/step compiles once per machine, not once per process: directory ``$SIXDOF_JAX_CACHE``
(default ``~/.cache/sixdof/jax``; ``SIXDOF_JAX_CACHE=off`` disables), compiles over
:data:`COMPILE_CACHE_MIN_SECONDS` are stored. A ``jax_compilation_cache_dir`` the user set (config or
``$JAX_COMPILATION_CACHE_DIR``) is left alone. The native backend keeps its compiled C next to it
(``compile_cache_dir()/native``).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import gymnasium as gym

from sixdof.dynamics.backend import HAS_JAX, DeferredModule

if TYPE_CHECKING:
    import jax
    import jax.numpy as jnp
else:
    jax, jnp = DeferredModule("jax", __name__, "jax"), DeferredModule("jax.numpy", __name__, "jnp")

__all__ = ["COMPILE_CACHE_MIN_SECONDS", "compile_cache_dir", "enable_compile_cache", "vector_compiler_options"]

_COMPILE_CACHE_DONE = False
COMPILE_CACHE_MIN_SECONDS = 0.5  # compiles shorter than this are not written to disk


def compile_cache_dir() -> str | None:
    """The directory sixdof would use for JAX's persistent compilation cache (None when disabled).

    ``$SIXDOF_JAX_CACHE`` (``off``/``0``/``false``/``none``/empty disables), else ``~/.cache/sixdof/jax``
    (``$XDG_CACHE_HOME/sixdof/jax`` when that is set)."""
    import os

    value = os.environ.get("SIXDOF_JAX_CACHE")
    if value is not None:
        if value.strip().lower() in ("", "off", "0", "false", "no", "none"):
            return None
        return os.path.abspath(os.path.expanduser(value))
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(base, "sixdof", "jax")


def enable_compile_cache() -> str | None:
    """Turn on JAX's persistent compilation cache for sixdof's jitted shells (once per process).

    Leaves JAX alone when the user already set ``jax_compilation_cache_dir`` (or ``$JAX_COMPILATION_CACHE_DIR``)
    or when :func:`compile_cache_dir` is disabled. Returns the cache directory in effect (None: none)."""
    global _COMPILE_CACHE_DONE
    if not HAS_JAX:
        return None
    current = getattr(jax.config, "jax_compilation_cache_dir")  # noqa: B009 (not in jax.config stubs)
    if _COMPILE_CACHE_DONE or current:
        _COMPILE_CACHE_DONE = True
        return current or None
    _COMPILE_CACHE_DONE = True
    path = compile_cache_dir()
    if path is None:
        return None
    import os

    try:
        os.makedirs(path, exist_ok=True)
    except OSError as e:  # read-only home etc.: run without the cache
        gym.logger.warn(f"sixdof: JAX compilation cache disabled, cannot create {path}: {e}")
        return None
    jax.config.update("jax_compilation_cache_dir", path)
    if getattr(jax.config, "jax_persistent_cache_min_compile_time_secs") == 1.0:  # noqa: B009  # JAX's default: not set by the user
        jax.config.update("jax_persistent_cache_min_compile_time_secs", COMPILE_CACHE_MIN_SECONDS)
    return path




# XLA:CPU hands reductions and fused dots to YNNPACK library kernels by default. In the vector step those are
# reductions over a sub-env's 4-6 components and the quad's 4x4 allocation products A w^2, where XLA's own loops
# were faster: QuadHover-v0 at N = 4096 ran 1.13x the steps/s with only the individual dots left to YNNPACK
# (1.06x with none), ROVStationKeep-v0 0.99x (in-process A/B, 15 interleaved rounds; ``python -m
# sixdof.benchmarks.envs --xla-options``). A jaxlib without the option (older than this one) compiles with its
# defaults.
_VECTOR_CPU_OPTIONS = {"xla_cpu_experimental_ynn_fusion_type": "LIBRARY_FUSION_TYPE_INDIVIDUAL_DOT"}
_VECTOR_OPTIONS: dict[str, str] | None = None


def vector_compiler_options() -> dict[str, str]:
    """The XLA compiler options of the vector env's jitted step and rollouts: :data:`_VECTOR_CPU_OPTIONS` on a
    CPU backend whose XLA accepts them (checked once per process on a tiny compile), else none."""
    global _VECTOR_OPTIONS
    if _VECTOR_OPTIONS is None:
        _VECTOR_OPTIONS = {}
        if jax.default_backend() == "cpu":
            try:
                jax.jit(lambda x: jnp.sum(x, axis=-1), compiler_options=_VECTOR_CPU_OPTIONS).lower(
                    jnp.zeros((8, 4))).compile()
                _VECTOR_OPTIONS = dict(_VECTOR_CPU_OPTIONS)
            except Exception:  # an XLA that does not know the option: its defaults
                pass
    return _VECTOR_OPTIONS

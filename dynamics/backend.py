"""Array-namespace selection and input validation shared by numpy and JAX code paths.

Every dynamics function in :mod:`sixdof.dynamics` is written once against an array namespace ``xp``
(``numpy`` or ``jax.numpy``). :func:`namespace` picks it from the arguments: if any argument holds a JAX
array (or tracer) the JAX namespace is used, otherwise numpy. Code never mutates its inputs in place and
never draws random numbers; noise enters through explicit arguments.
"""

from __future__ import annotations

from typing import Any, TypeAlias

import numpy as np

try:  # JAX is an optional dependency (extra ``[jax]``).
    import jax
    import jax.numpy as jnp

    HAS_JAX = True
except ImportError:  # pragma: no cover - exercised only without jax installed
    jax = None  # type: ignore[assignment]
    jnp = None  # type: ignore[assignment]
    HAS_JAX = False

#: numpy.ndarray or jax.Array (Any for the type checker: jax and numpy share no protocol that mypy accepts for
#: both, and every dynamics function also takes Python scalars where it takes arrays). The one alias for all of
#: sixdof.dynamics, sixdof.envs and sixdof.identify; ``Union[np.ndarray, jax.Array]`` was tried and rejected
#: for the scalar defaults and arguments (``altitude: Array = 0.0``) it flags.
Array: TypeAlias = Any

__all__ = [
    "Array",
    "HAS_JAX",
    "namespace",
    "is_jax",
    "is_tracer",
    "materialize",
    "matvec",
    "matvec_columns",
    "stack",
    "check_array",
    "require_jax",
]


def is_jax(x: Any) -> bool:
    """True if ``x`` is a JAX array or tracer."""
    return HAS_JAX and isinstance(x, jax.Array)


def is_tracer(x: Any) -> bool:
    """True if ``x`` is an abstract JAX value (inside ``jit``/``vmap``/``grad``)."""
    return HAS_JAX and isinstance(x, jax.core.Tracer)


def _leaves(obj: Any):
    if HAS_JAX:
        return jax.tree_util.tree_leaves(obj)
    if isinstance(obj, (list, tuple)):
        out = []
        for o in obj:
            out.extend(_leaves(o))
        return out
    if hasattr(obj, "__dataclass_fields__"):
        return [getattr(obj, f) for f in obj.__dataclass_fields__]
    return [obj]


_PLAIN = (np.ndarray, np.generic, float, int, bool, complex, type(None), str)
_F64 = np.dtype(np.float64)


def namespace(*args: Any):
    """Return ``jax.numpy`` if any leaf of ``args`` is a JAX array, else ``numpy``.

    Parameter dataclasses cache the answer for their own leaves (set at construction and at pytree
    unflattening), so the numpy path does not flatten a parameter tree on every call.
    """
    if not HAS_JAX:
        return np
    for a in args:
        if isinstance(a, _PLAIN):
            continue
        if isinstance(a, jax.Array):
            return jnp
        flag = getattr(a, "_sixdof_holds_jax", None)
        if flag is not None:
            if flag:
                return jnp
            continue
        for leaf in _leaves(a):
            if isinstance(leaf, jax.Array):
                return jnp
    return np


def stack(xp: Any, items: Any) -> Any:
    """``xp.stack(items)`` (a new leading axis). With numpy it is ``np.array(items)``: the same values about 10x
    faster for the 0-d and 3-vector pieces the models assemble (np.stack ~9 us per call, np.array ~1 us)."""
    if xp is np:
        return np.array(items)
    return xp.stack(items)


def matvec(M: Any, v: Any) -> Any:
    """M v for a small matrix: a BLAS matvec on numpy (the pinned rounding), a sum of columns on JAX, so that
    under vmap it is elementwise over the batch instead of a batched dot of tiny matrices."""
    xp = namespace(M, v)
    return M @ v if xp is np else matvec_columns(M, v)


def matvec_columns(M: Any, v: Any) -> Any:
    """M v for a small M, written as a sum of columns (elementwise under vmap)."""
    n = M.shape[1]
    out = M[:, 0] * v[0]
    for j in range(1, n):
        out = out + M[:, j] * v[j]
    return out


def materialize(xp: Any, x: Any) -> Any:
    """``x`` unchanged; on JAX through ``lax.optimization_barrier``, so XLA computes it once into a buffer.

    For a value that fans out into many outputs of one small vector (a force F into the wrench [F; r x F]):
    under ``vmap`` XLA:CPU fuses the producer into every element of the consuming ``concatenate`` and
    recomputes it per element (scalar code over a (batch, 6) row-major array), including its sines and square
    roots. Materialising F first was 1.08x-1.20x faster for the AUVDepth-v0 vector step at N = 4096 (four
    in-process A/B runs); the same barrier elsewhere (the quadcopter derivative, the ROV's terms) measured
    0.92x-1.08x, so it is used only where it was measured to pay. The values are the same; gradients and vmap
    pass through. Identity on numpy."""
    if xp is np or not HAS_JAX:
        return x
    return jax.lax.optimization_barrier(x)


def require_jax() -> None:
    """Raise an ImportError with an installation hint if JAX is missing."""
    if not HAS_JAX:
        raise ImportError("this feature needs JAX: pip install 'sixdof[jax]'")


def check_array(name: str, x: Any, shape: tuple[int, ...] | None = None) -> Any:
    """Validate an input array: shape and finiteness; returns it as a float array.

    Raises ``ValueError`` naming ``name`` with the offending shape or the indices of non-finite values.
    Inside JAX transformations only the (static) shape is checked.
    """
    if type(x) is np.ndarray and x.dtype == _F64 and (shape is None or x.shape == tuple(shape)):
        if np.isfinite(x).all():  # the common numpy case, without the conversions below
            return x
    if is_jax(x):
        arr = x
    else:
        try:
            arr = np.asarray(x, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{name} must be a numeric array, got {type(x).__name__}: {exc}") from None
    if shape is not None and tuple(arr.shape) != tuple(shape):
        raise ValueError(f"{name} must have shape {tuple(shape)}, got {tuple(arr.shape)}")
    if not is_tracer(arr):
        finite = np.isfinite(np.asarray(arr))
        if not finite.all():
            bad = np.argwhere(~finite)[:5].tolist()
            vals = np.asarray(arr)[~finite][:5].tolist()
            raise ValueError(f"{name} contains non-finite values {vals} at indices {bad}")
    return arr

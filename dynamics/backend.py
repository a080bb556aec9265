"""Array-namespace selection and input validation shared by numpy and JAX code paths.

Every dynamics function in :mod:`sixdof.dynamics` is written once against an array namespace ``xp``
(``numpy`` or ``jax.numpy``). :func:`namespace` picks it from the arguments: if any argument holds a JAX
array (or tracer) the JAX namespace is used, otherwise numpy. Code never mutates its inputs in place and
never draws random numbers; noise enters through explicit arguments.
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.util
import sys
from typing import TYPE_CHECKING, Any, Callable, TypeAlias

import numpy as np


def _jax_installed() -> bool:
    try:
        return importlib.util.find_spec("jax") is not None
    except (ImportError, ValueError, AttributeError):  # ValueError: sys.modules["jax"] set to None (blocked)
        return False


#: JAX is installed (an optional dependency, extra ``[jax]``). It is imported only when a JAX path first needs
#: it (:class:`DeferredModule`), so a numpy-only process never pays its import (about 1.3 s on the CI machine).
HAS_JAX = _jax_installed()


class DeferredModule:
    """Stand-in for a module imported at its first attribute access; it then puts the module itself in
    ``owner``'s globals under ``alias``, so later lookups there cost nothing extra.

    ``jax = DeferredModule("jax", __name__, "jax")`` in a module keeps ``import sixdof`` and the numpy
    backend free of the JAX import."""

    def __init__(self, name: str, owner: str, alias: str):
        self._name, self._owner, self._alias = name, owner, alias

    def __getattr__(self, attr: str) -> Any:
        if attr.startswith("__"):  # copy/pickle/inspect probing the stand-in: not a reason to import
            raise AttributeError(attr)
        module = importlib.import_module(self._name)
        setattr(sys.modules[self._owner], self._alias, module)
        return getattr(module, attr)


def jax_loaded() -> bool:
    """True once JAX is imported in this process (by sixdof or anyone): until then no value can be a JAX array."""
    if not HAS_JAX or sys.modules.get("jax") is None:
        return False
    if _ON_JAX_IMPORT:  # imported past the import hook (a loader it could not wrap): register now
        _run_jax_callbacks()
    return True


_ON_JAX_IMPORT: list[Callable[[], None]] = []  # run once, right after JAX's own import (when_jax_imported)


class _JaxImportHook(importlib.abc.MetaPathFinder):
    """Finds ``jax`` as the rest of ``sys.meta_path`` would, and runs the :func:`when_jax_imported` callbacks
    right after the module has executed, before the importer gets it. Removes itself at that first import."""

    def find_spec(self, name: str, path: Any = None, target: Any = None) -> Any:
        if name != "jax":
            return None
        if self in sys.meta_path:
            sys.meta_path.remove(self)
        spec = importlib.util.find_spec("jax")
        loader = getattr(spec, "loader", None)
        if loader is None or not hasattr(loader, "exec_module"):
            return spec  # a loader without exec_module: the callbacks run at the next jax_loaded() instead
        exec_module = loader.exec_module

        def exec_then_register(module: Any) -> None:
            exec_module(module)
            _run_jax_callbacks()

        loader.exec_module = exec_then_register
        return spec


def _run_jax_callbacks() -> None:
    while _ON_JAX_IMPORT:
        _ON_JAX_IMPORT.pop(0)()


def when_jax_imported(callback: Callable[[], None]) -> None:
    """Run ``callback`` now if JAX is imported, else right after its import (whoever imports it): how the
    parameter dataclasses register as pytrees without importing JAX themselves."""
    if jax_loaded():
        callback()
        return
    _ON_JAX_IMPORT.append(callback)
    if not any(isinstance(f, _JaxImportHook) for f in sys.meta_path):
        sys.meta_path.insert(0, _JaxImportHook())


def _jax_numpy() -> Any:
    """The module ``jax.numpy`` itself (what :func:`namespace` returns), imported if need be."""
    return sys.modules.get("jax.numpy") or importlib.import_module("jax.numpy")


if TYPE_CHECKING:
    import jax
    import jax.numpy as jnp
else:
    jax = DeferredModule("jax", __name__, "jax")
    jnp = DeferredModule("jax.numpy", __name__, "jnp")

#: numpy.ndarray or jax.Array (Any for the type checker: jax and numpy share no protocol that mypy accepts for
#: both, and every dynamics function also takes Python scalars where it takes arrays). The one alias for all of
#: sixdof.dynamics, sixdof.envs and sixdof.identify; ``Union[np.ndarray, jax.Array]`` was tried and rejected
#: for the scalar defaults and arguments (``altitude: Array = 0.0``) it flags.
Array: TypeAlias = Any

__all__ = [
    "Array",
    "HAS_JAX",
    "DeferredModule",
    "jax_loaded",
    "when_jax_imported",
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
    return jax_loaded() and isinstance(x, jax.Array)


def is_tracer(x: Any) -> bool:
    """True if ``x`` is an abstract JAX value (inside ``jit``/``vmap``/``grad``)."""
    return jax_loaded() and isinstance(x, jax.core.Tracer)


def _leaves(obj: Any):
    if jax_loaded():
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
    if not jax_loaded():  # nothing can hold a JAX array before JAX is imported
        return np
    for a in args:
        if isinstance(a, _PLAIN):
            continue
        if isinstance(a, jax.Array):
            return _jax_numpy()
        flag = getattr(a, "_sixdof_holds_jax", None)
        if flag is not None:
            if flag:
                return _jax_numpy()
            continue
        for leaf in _leaves(a):
            if isinstance(leaf, jax.Array):
                return _jax_numpy()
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

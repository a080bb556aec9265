"""Frozen parameter dataclasses that are also JAX pytrees.

Use :func:`params_dataclass` instead of ``dataclasses.dataclass``::

    @params_dataclass
    class MotorParams:
        tau: float = 0.03      # time constant [s]
        n_motors: int = static_field(4)

        def validate(self) -> None:
            require_positive("tau", self.tau, "s")

All fields are pytree leaves (so ``jax.vmap``/``jax.grad`` act on them) except those declared with
:func:`static_field`. ``validate`` runs at construction (and on ``dataclasses.replace``) with concrete values,
never on tracers, so invalid parameter sets fail early with a message naming the value.
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING, Any, Callable, Mapping, TypeVar

import numpy as np

from sixdof.dynamics.backend import HAS_JAX, DeferredModule, jax_loaded, is_tracer, when_jax_imported

if TYPE_CHECKING:
    import jax
else:
    jax = DeferredModule("jax", __name__, "jax")

T = TypeVar("T")

__all__ = [
    "params_dataclass",
    "static_field",
    "array_field",
    "require_positive",
    "require_nonnegative",
    "require_spd",
    "to_dict",
    "from_dict",
    "replace",
    "replace_unchecked",
]

_STATIC = "sixdof_static"


def static_field(default: Any = dataclasses.MISSING, **kw: Any) -> Any:
    """A dataclass field that is static (not a pytree leaf): integers, flags, names."""
    md = dict(kw.pop("metadata", {}) or {})
    md[_STATIC] = True
    return dataclasses.field(default=default, metadata=md, **kw)


def array_field(value: Any) -> Any:
    """A field defaulting to a (read-only float64) copy of ``value``."""
    def make() -> np.ndarray:
        a = np.array(value, dtype=np.float64)
        a.setflags(write=False)
        return a

    return dataclasses.field(default_factory=make)


def _any_tracer(obj: Any) -> bool:
    """True when a field, or a value of a mapping field (e.g. ``effects``), is a JAX tracer."""
    for f in dataclasses.fields(obj):
        v = getattr(obj, f.name)
        if is_tracer(v) or (isinstance(v, Mapping) and any(is_tracer(x) for x in v.values())):
            return True
    return False


if TYPE_CHECKING:  # tell type checkers that the decorator makes a frozen dataclass (PEP 681)
    from typing_extensions import dataclass_transform
else:
    def dataclass_transform(**_: Any) -> Callable[[T], T]:
        return lambda f: f


@dataclass_transform(frozen_default=True, field_specifiers=(dataclasses.field,))
def params_dataclass(cls: type[T]) -> type[T]:
    """Make ``cls`` a frozen dataclass, register it as a JAX pytree and run ``validate`` on construction."""
    user_post_init: Callable | None = getattr(cls, "__post_init__", None)

    def __post_init__(self) -> None:  # noqa: N807
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if isinstance(v, (list, tuple)) and not f.metadata.get(_STATIC):
                a = np.array(v, dtype=np.float64)
                a.setflags(write=False)
                object.__setattr__(self, f.name, a)
        if user_post_init is not None:
            user_post_init(self)
        object.__setattr__(self, _XP_FLAG, _holds_jax(tuple(getattr(self, f.name) for f in dataclasses.fields(self))))
        validate = getattr(self, "validate", None)
        if validate is not None and not _any_tracer(self) and _all_concrete(self):
            validate()

    cls.__post_init__ = __post_init__  # type: ignore[attr-defined]  # hook added to the class being decorated
    dc: Any = dataclasses.dataclass(frozen=True, eq=False)(cls)
    if HAS_JAX:
        fields = dataclasses.fields(dc)
        data = tuple(f.name for f in fields if not f.metadata.get(_STATIC))
        meta = tuple(f.name for f in fields if f.metadata.get(_STATIC))

        def flatten_with_keys(obj):
            children = tuple((jax.tree_util.GetAttrKey(n), getattr(obj, n)) for n in data)
            return children, tuple(getattr(obj, n) for n in meta)

        def flatten(obj):
            return tuple(getattr(obj, n) for n in data), tuple(getattr(obj, n) for n in meta)

        def unflatten(aux, children):
            obj = object.__new__(dc)
            for n, c in zip(data, children):
                object.__setattr__(obj, n, c)
            for n, m in zip(meta, aux):
                object.__setattr__(obj, n, m)
            object.__setattr__(obj, _XP_FLAG, _holds_jax(children))
            return obj

        # a pytree as soon as JAX is imported (now, or later by whoever imports it)
        when_jax_imported(lambda: jax.tree_util.register_pytree_with_keys(dc, flatten_with_keys, unflatten, flatten))
    return dc


_XP_FLAG = "_sixdof_holds_jax"  # cached answer of "does any leaf hold a JAX array?" (see backend.namespace)


def _holds_jax(values: Any) -> bool:
    if not jax_loaded():
        return False
    return any(isinstance(leaf, jax.Array) for leaf in jax.tree_util.tree_leaves(values))


def _all_concrete(obj: Any) -> bool:
    """False when leaves are placeholders used by JAX internals (``object()`` sentinels, None)."""
    for f in dataclasses.fields(obj):
        v = getattr(obj, f.name)
        if v is None or type(v) is object:
            return False
    return True


def replace_unchecked(obj: T, **changes: Any) -> T:
    """A copy of ``obj`` with ``changes`` and *without* running ``validate``: for inner loops (a fit's
    predictions) that build many parameter sets from already-validated values; the result of such a loop is
    validated once (e.g. :func:`sixdof.identify.load` constructs it with :func:`replace`)."""
    new = object.__new__(type(obj))
    for f in dataclasses.fields(obj):  # type: ignore[arg-type]  # obj is a params dataclass
        object.__setattr__(new, f.name, changes.pop(f.name) if f.name in changes else getattr(obj, f.name))
    if changes:
        raise ValueError(f"unknown parameter(s) for {type(obj).__name__}: {sorted(changes)}")
    object.__setattr__(new, _XP_FLAG, _holds_jax(tuple(getattr(new, f.name) for f in dataclasses.fields(new))))  # type: ignore[arg-type]
    return new


def replace(obj: T, **changes: Any) -> T:
    """``dataclasses.replace`` that re-validates."""
    return dataclasses.replace(obj, **changes)  # type: ignore[type-var]  # T unbound: callers pass dataclasses


def _value_str(v: Any) -> str:
    a = np.asarray(v)
    return str(a.tolist()) if a.ndim else f"{float(a):g}"


def require_positive(name: str, value: Any, unit: str = "") -> None:
    """Raise ValueError unless every element of ``value`` is finite and > 0."""
    a = np.asarray(value, dtype=np.float64)
    if not np.all(np.isfinite(a)) or np.any(a <= 0):
        raise ValueError(f"parameter {name} must be positive and finite{f' [{unit}]' if unit else ''}, got {_value_str(value)}")


def require_nonnegative(name: str, value: Any, unit: str = "") -> None:
    """Raise ValueError unless every element of ``value`` is finite and >= 0."""
    a = np.asarray(value, dtype=np.float64)
    if not np.all(np.isfinite(a)) or np.any(a < 0):
        raise ValueError(f"parameter {name} must be non-negative and finite{f' [{unit}]' if unit else ''}, got {_value_str(value)}")


def require_spd(name: str, matrix: Any, rcond_min: float = 1e-8) -> None:
    """Raise ValueError unless ``matrix`` is symmetric positive definite and well conditioned.

    The symmetric part is tested (Fossen's M = M_RB + M_A is symmetric for a body at rest in an ideal fluid).
    ``rcond`` is the ratio of the smallest to the largest eigenvalue.
    """
    m = np.asarray(matrix, dtype=np.float64)
    if m.ndim != 2 or m.shape[0] != m.shape[1]:
        raise ValueError(f"{name} must be a square matrix, got shape {m.shape}")
    if not np.all(np.isfinite(m)):
        raise ValueError(f"{name} contains non-finite entries")
    sym = 0.5 * (m + m.T)
    eig = np.linalg.eigvalsh(sym)
    if eig[0] <= 0:
        raise ValueError(f"{name} must be positive definite, smallest eigenvalue is {eig[0]:.6g}")
    rcond = eig[0] / eig[-1]
    if rcond < rcond_min:
        raise ValueError(f"{name} is ill-conditioned: rcond {rcond:.3g} < {rcond_min:g}")


def to_dict(obj: Any) -> dict[str, Any]:
    """JSON-friendly dict of a params dataclass (nested dataclasses become dicts, arrays lists)."""
    out: dict[str, Any] = {}
    for f in dataclasses.fields(obj):
        v = getattr(obj, f.name)
        if dataclasses.is_dataclass(v):
            out[f.name] = to_dict(v)
        elif isinstance(v, dict):  # e.g. the effects mapping (name -> array)
            out[f.name] = {k: (np.asarray(a).tolist() if np.ndim(a) else float(np.asarray(a))) for k, a in v.items()}
        elif isinstance(v, np.ndarray) or hasattr(v, "__array__"):
            a = np.asarray(v)
            out[f.name] = a.tolist() if a.ndim else a.item()
        else:
            out[f.name] = v
    return out


def from_dict(cls: type[T], data: dict[str, Any]) -> T:
    """Inverse of :func:`to_dict`; unknown keys raise ValueError naming them."""
    names = {f.name: f for f in dataclasses.fields(cls)}  # type: ignore[arg-type]  # T unbound: cls is a dataclass
    unknown = sorted(set(data) - set(names))
    if unknown:
        raise ValueError(f"unknown parameter(s) for {cls.__name__}: {unknown}")
    kwargs = {}
    hints = {f.name: f.type for f in dataclasses.fields(cls)}  # type: ignore[arg-type]  # as above
    for k, v in data.items():
        fld = names[k]
        default = fld.default_factory() if fld.default_factory is not dataclasses.MISSING else fld.default
        if dataclasses.is_dataclass(default) and isinstance(v, dict):
            kwargs[k] = from_dict(type(default), v)
        else:
            kwargs[k] = v
    del hints
    return cls(**kwargs)

"""Identifiable effects: the registry shared by every vehicle model, the envs and the identification.

An *effect* is a physical term the nominal model of a vehicle does not declare (a weak rotor, a shifted
centre of mass, an ocean current, a DVL bias ...). It lives inside the vehicle's parameter pytree as one
entry of the mapping ``params.effects`` (effect name -> parameter array). An entry that is absent is the
neutral effect and costs nothing: the dict keys are part of the pytree structure, so a jitted step built for
a vehicle without effects contains none of their operations. An entry that is present is applied by the
vehicle's one model (its derivative, actuator or sensor function), wherever that model runs: env step,
identification model, synthetic data generator.

Each vehicle family keeps a registry (``name -> EffectSpec``; see :mod:`sixdof.dynamics.quad_effects` and
:mod:`sixdof.dynamics.marine_effects`). An ``EffectSpec`` says the shape, unit and neutral value of the
parameter and which function applies it. Adding an effect = one term function + one registry entry.

Dotted parameter paths reach into the mapping: ``"effects.thrust_factor"`` (a whole array) and
``"effects.thrust_factor[2]"`` (one element) address the same value in the vehicle params that the
identification fits and the envs randomise (see :func:`get_path` / :func:`set_path`).
"""

from __future__ import annotations

import dataclasses
import re
from dataclasses import dataclass
from typing import Any, Callable, Mapping

import numpy as np

__all__ = [
    "EffectSpec",
    "EffectRegistry",
    "make_effects",
    "get_path",
    "split_index",
    "with_element",
    "set_path",
    "effects_to_json",
]


@dataclass(frozen=True)
class EffectSpec:
    """One identifiable effect: its parameter's ``shape``, ``unit``, ``neutral`` value (the effect vanishes)
    and a one-line physical ``description`` (with frame and reference). ``term`` is the function of the
    vehicle model that applies it (documentation and registry bookkeeping; the model calls it)."""

    name: str
    shape: tuple[int, ...]
    unit: str
    neutral: float
    description: str
    term: Callable[..., Any] | None = None

    def neutral_value(self) -> np.ndarray:
        return np.full(self.shape, float(self.neutral))


class EffectRegistry(dict):
    """``name -> EffectSpec`` of one vehicle family, with validation of effect mappings."""

    def __init__(self, family: str, specs: tuple[EffectSpec, ...] = ()):
        super().__init__()
        self.family = family
        for s in specs:
            self.register(s)

    def register(self, spec: EffectSpec) -> EffectSpec:
        if spec.name in self:
            raise ValueError(f"{self.family} effect {spec.name!r} registered twice")
        self[spec.name] = spec
        return spec

    def check(self, effects: Mapping[str, Any]) -> None:
        """Raise ValueError naming an unknown effect, a wrong shape or a non-finite value."""
        for name, value in effects.items():
            if name not in self:
                raise ValueError(f"unknown {self.family} effect {name!r}; known: {sorted(self)}")
            if _is_placeholder(value):
                continue
            a = np.asarray(value, dtype=np.float64)
            spec = self[name]
            if a.shape != spec.shape:
                raise ValueError(f"effect {name} must have shape {spec.shape} [{spec.unit}], got {a.shape}")
            if not np.all(np.isfinite(a)):
                raise ValueError(f"effect {name} must be finite [{spec.unit}], got {a.tolist()}")


def _is_placeholder(value: Any) -> bool:
    from sixdof.dynamics.backend import is_tracer

    return value is None or type(value) is object or is_tracer(value)


def make_effects(registry: EffectRegistry, values: Mapping[str, Any] | None) -> dict[str, Any]:
    """A validated effects mapping (read-only float64 arrays; JAX arrays and tracers are kept as they are)."""
    from sixdof.dynamics.backend import is_jax

    out: dict[str, Any] = {}
    for name, value in dict(values or {}).items():
        if is_jax(value) or _is_placeholder(value):
            out[name] = value
            continue
        a = np.array(value, dtype=np.float64)
        a.setflags(write=False)
        out[name] = a
    registry.check(out)
    return out


_INDEX = re.compile(r"^(\w+)\[(\d+)\]$")


def split_index(part: str) -> tuple[str, int | None]:
    """``"name[i]"`` -> ``("name", i)``; ``"name"`` -> ``("name", None)`` (one part of a dotted path)."""
    m = _INDEX.match(part)
    return (m.group(1), int(m.group(2))) if m else (part, None)


def get_path(obj: Any, path: str) -> Any:
    """Value at a dotted ``path`` of nested params dataclasses and mappings; ``name[i]`` picks element i.

    A mapping level that lacks the key raises a KeyError-derived ValueError naming the path."""
    for part in path.split("."):
        key, idx = split_index(part)
        if isinstance(obj, Mapping):
            if key not in obj:
                raise ValueError(f"no entry {key!r} in {path!r} (present: {sorted(obj)})")
            obj = obj[key]
        else:
            if not hasattr(obj, key):
                raise ValueError(f"{type(obj).__name__} has no parameter {key!r} (in {path!r})")
            obj = getattr(obj, key)
        if idx is not None:
            obj = obj[idx]
    return obj


def set_path(obj: Any, path: str, value: Any, default: Any = None) -> Any:
    """A copy of ``obj`` with the value at dotted ``path`` replaced (dataclasses re-validated).

    For a mapping level that lacks the key, the entry is created from ``default`` (the neutral value of an
    effect, needed when only one element ``name[i]`` is set); without a default the value itself is used.
    """
    head, _, rest = path.partition(".")
    key, idx = split_index(head)
    if isinstance(obj, Mapping):
        current = obj[key] if key in obj else default
    else:
        if not hasattr(obj, key):
            raise ValueError(f"{type(obj).__name__} has no parameter {key!r} (in {path!r})")
        current = getattr(obj, key)
    if rest:
        new = set_path(current, rest, value, default)
    elif idx is not None:
        if current is None:
            raise ValueError(f"cannot set element {idx} of absent {key!r} without a default (in {path!r})")
        new = with_element(current, idx, value)
    else:
        new = value
    if idx is not None and rest:
        raise ValueError(f"indexing is only allowed on the last part of a path, got {path!r}")
    if isinstance(obj, Mapping):
        d = dict(obj)
        d[key] = new
        return d
    return dataclasses.replace(obj, **{key: new})


def with_element(arr: Any, idx: int, value: Any) -> Any:
    """``arr`` with element ``idx`` replaced (numpy copy, or ``.at[].set`` when either side is a JAX value)."""
    from sixdof.dynamics.backend import is_jax

    if is_jax(arr) or is_jax(value):
        import jax.numpy as jnp

        return jnp.asarray(arr).at[idx].set(value)
    a = np.array(arr, dtype=np.float64)
    a[idx] = float(value)
    return a


def effects_to_json(effects: Mapping[str, Any]) -> dict[str, Any]:
    """JSON-friendly copy of an effects mapping (arrays -> lists / floats)."""
    out = {}
    for k, v in effects.items():
        a = np.asarray(v)
        out[k] = a.tolist() if a.ndim else float(a)
    return out

"""The one mapping from a fitted parameter vector to the vehicle's dynamics parameters.

Every :class:`~sixdof.identify.model_data.ParamSpec` of a grey-box model names the dotted ``path`` of its value
in the vehicle parameters (``"mass"``, ``"motor_tau"``, ``"effects.thrust_factor[2]"``, ...). Effects whose
parameters sit at their neutral values are left out of ``params.effects`` (absent = neutral = zero cost in the
simulation); all others are set. The identification model evaluates its predictions on the parameters this
function returns, and :func:`sixdof.identify.load` returns them: the loop's model and the simulator are the same
by construction.
"""

from __future__ import annotations

from typing import Any, Mapping, Sequence

import numpy as np

from sixdof.dynamics.effects import EffectRegistry, set_path, split_index, with_element
from sixdof.identify.model_data import ParamSpec

__all__ = ["params_from_theta", "effect_name_of_path"]


def effect_name_of_path(path: str) -> str | None:
    """``"effects.thrust_factor[2]"`` -> ``"thrust_factor"``; None for a path outside ``effects``."""
    if not path.startswith("effects."):
        return None
    return path.split(".", 1)[1].split("[", 1)[0]


def params_from_theta(base: Any, specs: Sequence[ParamSpec], theta: Mapping[str, float] | Sequence[float],
                      registry: EffectRegistry, *, keep_neutral: bool = False, validate: bool = True,
                      extra: Mapping[str, Any] | None = None) -> Any:
    """``base`` vehicle params with every spec's value written at its path (``offset + factor * value``).

    ``theta`` is a dict name -> value or a vector in the order of ``specs``. Specs without a path are model-only
    quantities (not part of the vehicle) and are skipped. Effect entries whose every element is at the spec's
    neutral value are dropped unless ``keep_neutral`` (absent = neutral). Works with numpy values and with JAX
    tracers (for fitting under ``jit``/``grad``).

    All values are gathered first and written with one ``dataclasses.replace`` of ``base`` (one validation), so
    the mapping is cheap enough to run inside every prediction of a fit; ``validate=False`` skips even that (a
    fit's inner loop: the bounds keep values physical, and the final parameters are validated when loaded).
    ``extra`` holds further top-level field values written in the same replace (e.g. a derived time constant).
    Paths deeper than ``field[.key][i]`` fall back to :func:`sixdof.dynamics.effects.set_path`.
    """
    import dataclasses

    values = theta if isinstance(theta, Mapping) else {s.name: theta[i] for i, s in enumerate(specs)}
    fields: dict[str, Any] = {}  # top-level field -> new value (arrays as lists of elements while building)
    effects: dict[str, Any] = dict(getattr(base, "effects", {}) or {})
    touched: dict[str, list[ParamSpec]] = {}
    deep: list[tuple[str, Any, Any]] = []
    for s in specs:
        if not s.path:
            continue
        v = s.offset + s.factor * values[s.name]
        name = effect_name_of_path(s.path)
        if name is not None:
            key, idx = split_index(s.path.split(".", 1)[1])
            if "." in key:
                deep.append((s.path, v, registry[name].neutral_value()))
                continue
            current = effects.get(name, registry[name].neutral_value())
            effects[name] = v if idx is None else with_element(current, idx, v)
            touched.setdefault(name, []).append(s)
            continue
        key, idx = split_index(s.path)
        if "." in key:
            deep.append((s.path, v, None))
            continue
        if idx is None:
            fields[key] = v
        else:
            current = fields.get(key, getattr(base, key))
            fields[key] = with_element(current, idx, v)
    if not keep_neutral:
        for name, ss in touched.items():
            try:
                at_neutral = all(float(values[s.name]) == s.neutral for s in ss)
                full = np.asarray(effects[name], dtype=float)
            except (TypeError, ValueError):  # traced values: keep
                continue
            except Exception:  # noqa: BLE001 - JAX tracer conversion errors
                continue
            if at_neutral and np.array_equal(full, registry[name].neutral_value()):
                del effects[name]
    if touched or "effects" in fields:
        fields["effects"] = effects
    fields.update(extra or {})
    if not fields:
        p = base
    elif validate:
        p = dataclasses.replace(base, **fields)
    else:
        from sixdof.dynamics.params import replace_unchecked

        p = replace_unchecked(base, **fields)
    for path, v, default in deep:
        p = set_path(p, path, v, default=default)
    return p

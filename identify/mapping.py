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

from sixdof.dynamics.effects import EffectRegistry, get_path, set_path
from sixdof.identify.model_data import ParamSpec

__all__ = ["params_from_theta", "effect_name_of_path"]


def effect_name_of_path(path: str) -> str | None:
    """``"effects.thrust_factor[2]"`` -> ``"thrust_factor"``; None for a path outside ``effects``."""
    if not path.startswith("effects."):
        return None
    return path.split(".", 1)[1].split("[", 1)[0]


def params_from_theta(base: Any, specs: Sequence[ParamSpec], theta: Mapping[str, float] | Sequence[float],
                      registry: EffectRegistry, *, keep_neutral: bool = False) -> Any:
    """``base`` vehicle params with every spec's value written at its path (``offset + factor * value``).

    ``theta`` is a dict name -> value or a vector in the order of ``specs``. Specs without a path are model-only
    quantities (not part of the vehicle) and are skipped. Effect entries whose every element is at the spec's
    neutral value are dropped unless ``keep_neutral`` (absent = neutral). Works with numpy values and with JAX
    tracers (for fitting under ``jit``/``grad``).
    """
    values = theta if isinstance(theta, Mapping) else {s.name: theta[i] for i, s in enumerate(specs)}
    p = base
    touched: dict[str, list[ParamSpec]] = {}
    for s in specs:
        if not s.path:
            continue
        v = s.offset + s.factor * values[s.name]
        name = effect_name_of_path(s.path)
        default = registry[name].neutral_value() if name is not None else None
        p = set_path(p, s.path, v, default=default)
        if name is not None:
            touched.setdefault(name, []).append(s)
    if keep_neutral:
        return p
    drop = []
    for name, ss in touched.items():
        try:
            vals = [float(values[s.name]) for s in ss]
        except (TypeError, ValueError):  # traced values: keep
            continue
        full = np.asarray(get_path(p, f"effects.{name}"), dtype=float)
        if all(abs(v - s.neutral) <= 0.0 for v, s in zip(vals, ss)) and np.allclose(
                full, registry[name].neutral_value(), rtol=0.0, atol=0.0):
            drop.append(name)
    if drop:
        import dataclasses

        eff = {k: v for k, v in p.effects.items() if k not in drop}
        p = dataclasses.replace(p, effects=eff)
    return p

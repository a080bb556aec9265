"""Reset-time domain randomisation of an env's parameters, seeded."""

from __future__ import annotations

from typing import Any, Callable, Mapping, cast

import gymnasium as gym
import numpy as np

from sixdof.dynamics.effects import get_path as _get
from sixdof.dynamics.effects import set_path as _set

__all__ = ["DomainRandomization"]


class DomainRandomization(gym.Wrapper):
    """Draw new parameters at every reset, from ranges or from a user function.

    ``ranges`` maps a dotted parameter path to ``(low, high)`` absolute bounds (uniform) or to a float
    ``r`` (relative: the nominal value times U(1 - r, 1 + r)); array parameters get one draw per element.
    Paths reach into mappings such as a vehicle's effects (``"vehicle.effects.thrust_factor"``, one element:
    ``"vehicle.effects.thrust_factor[2]"``; see :func:`sixdof.dynamics.effects.get_path`).
    ``sampler(rng, nominal_params) -> params`` replaces ``ranges`` for anything else. The draws come from
    ``self.rng`` (a numpy Generator), seeded by ``reset(seed=...)``, and the sampled parameters are validated (an
    impossible draw such as a negative mass raises). The episode's parameters are in ``info["params"]``.

    Example:
        >>> import gymnasium as gym, sixdof
        >>> from sixdof.wrappers import DomainRandomization
        >>> env = DomainRandomization(gym.make("QuadHover-v0"), {"vehicle.mass": (0.025, 0.035), "vehicle.k_T": 0.1})
        >>> obs, info = env.reset(seed=0)
        >>> 0.025 <= float(info["params"].vehicle.mass) <= 0.035
        True

    For native vector envs use the ``randomize=`` constructor argument (per sub-env, inside the jitted reset).
    """

    def __init__(self, env: gym.Env, ranges: Mapping[str, Any] | None = None,
                 sampler: Callable[[np.random.Generator, Any], Any] | None = None):
        super().__init__(env)
        if (ranges is None) == (sampler is None):
            raise ValueError("give exactly one of ranges or sampler")
        self.nominal = cast(Any, env.unwrapped).params  # the sixdof env behind gymnasium's generic Env type
        self.ranges = dict(ranges or {})
        for path, spec in self.ranges.items():
            _get(self.nominal, path)
            if isinstance(spec, (tuple, list)):
                if len(spec) != 2 or not float(spec[0]) <= float(spec[1]):
                    raise ValueError(f"range for {path!r} must be (low, high) with low <= high, got {spec!r}")
            elif not 0.0 <= float(spec) < 1.0:
                raise ValueError(f"relative range for {path!r} must be in [0, 1), got {spec!r}")
        self.sampler = sampler
        self.rng: np.random.Generator | None = None

    def sample(self) -> Any:
        """New parameters drawn from the wrapper's generator."""
        rng = cast(np.random.Generator, self.rng)  # seeded by reset()
        if self.sampler is not None:
            return self.sampler(rng, self.nominal)
        params = self.nominal
        for path, spec in self.ranges.items():
            value = np.asarray(_get(self.nominal, path), dtype=np.float64)
            if isinstance(spec, (tuple, list)):
                new = rng.uniform(float(spec[0]), float(spec[1]), size=value.shape)
            else:
                new = value * rng.uniform(1.0 - float(spec), 1.0 + float(spec), size=value.shape)
            params = _set(params, path, float(new) if new.ndim == 0 else new)
        return params

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        if seed is not None:
            self.rng = np.random.default_rng(seed)
        elif self.rng is None:
            self.rng = np.random.default_rng(int(self.env.unwrapped.np_random.integers(2**63 - 1)))
        params = self.sample()
        obs, info = self.env.reset(seed=seed, options={**(options or {}), "params": params})
        info["params"] = params
        return obs, info

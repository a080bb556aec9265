"""Small pieces shared by the task modules: sample streams, action scaling, bounded rewards."""

from __future__ import annotations

import math
from typing import Any

from sixdof.dynamics.backend import namespace

Array = Any

__all__ = ["Samples", "repeat", "scale_action", "tracking_reward", "wrap_angle", "check_vehicle_name"]


class Samples:
    """Hands out consecutive slices of the normal and uniform sample arrays a task step receives.

    Slice sizes are static Python ints, so this works under jit. ``check_consumed`` verifies, at trace
    time, that a task's declared noise sizes equal what it used.
    """

    def __init__(self, normal: Array, uniform: Array):
        self._normal, self._uniform = normal, uniform
        self._i = 0
        self._j = 0

    def normal(self, n: int) -> Array:
        out = self._normal[self._i : self._i + n]
        self._i += n
        return out

    def uniform(self, n: int) -> Array:
        out = self._uniform[self._j : self._j + n]
        self._j += n
        return out

    def check_consumed(self) -> None:
        if self._i != len(self._normal) or self._j != len(self._uniform):
            raise RuntimeError(
                f"task consumed {self._i}/{len(self._normal)} normal and {self._j}/{len(self._uniform)} uniform samples"
            )


def scale_action(a: Array, low: Array, high: Array) -> Array:
    """Map a normalised action in [-1, 1] onto [low, high] (elementwise)."""
    return low + 0.5 * (a + 1.0) * (high - low)


def tracking_reward(error: Array, scale: float) -> Array:
    """Bounded shaping term in (0, 1]: 1 at zero error, exp(-1) at |error| = scale."""
    xp = namespace(error)
    return xp.exp(-xp.sum(error * error) / (scale * scale))


def wrap_angle(a: Array) -> Array:
    """Wrap an angle [rad] to (-pi, pi]: ``pi - ((pi - a) mod 2 pi)``.

    The same angle as ``atan2(sin a, cos a)`` without the three transcendental calls: XLA:CPU evaluates atan2
    with scalar code, and that one wrap cost ~0.4 ms of the ROVStationKeep-v0 vector step at N = 4096 (~3 %)."""
    xp = namespace(a)
    return math.pi - xp.mod(math.pi - a, 2.0 * math.pi)


def repeat(n: int, body: Any, carry: Any) -> Any:
    """Apply ``carry = body(carry)`` ``n`` times: ``lax.fori_loop`` for JAX values (compiled once, not
    unrolled, so physics substeps do not multiply compile time), a Python loop for numpy."""
    if n == 1:
        return body(carry)
    from sixdof.dynamics.backend import jax, jax_loaded

    if jax_loaded() and any(isinstance(leaf, jax.Array) for leaf in jax.tree_util.tree_leaves(carry)):
        return jax.lax.fori_loop(0, n, lambda _, c: body(c), carry)
    for _ in range(n):
        carry = body(carry)
    return carry


def check_vehicle_name(overrides: dict, params_type: str, names: tuple) -> None:
    """Pop and check ``vehicle=`` from an env's kwargs: a vehicle *name* in ``names`` only; vehicle parameters
    go in ``params=`` (a ValueError says so, naming the bad value)."""
    if "vehicle" in overrides:
        v = overrides.pop("vehicle")
        if not (isinstance(v, str) and v in names):
            raise ValueError(f"vehicle must be one of {list(names)} (a name); pass vehicle parameters as "
                             f"params=<{params_type}>, got {repr(v) if isinstance(v, str) else type(v).__name__}")

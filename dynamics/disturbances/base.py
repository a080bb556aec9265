"""Interfaces and small shared helpers of the environmental-disturbance components.

A stochastic disturbance is a set of pure functions with explicit state (a pytree); it never draws random
numbers. The caller draws ``noise_size`` independent standard-normal samples per step (numpy ``Generator``
or ``jax.random``) and passes them in, so runs are reproducible and ``jit``/``vmap``/``scan`` friendly.
"""

from __future__ import annotations

from typing import Any, NamedTuple, Protocol, TypeVar

import numpy as np

from sixdof.dynamics.backend import Array, check_array, is_tracer, namespace
from sixdof.dynamics.params import params_dataclass, static_field
from sixdof.dynamics.rotations import quat_to_rotmat

S = TypeVar("S")
P = TypeVar("P", contravariant=True)

__all__ = [
    "StochasticDisturbance",
    "DisturbanceFunctions",
    "ConstantWrenchParams",
    "constant_wrench",
    "check_dt",
    "check_noise",
]


class StochasticDisturbance(Protocol[S, P]):
    """Interface of a stochastic disturbance process.

    ``noise_size``: number of standard-normal samples ``step`` consumes per call.
    ``init(params) -> state``; ``step(state, params, dt, noise, **kw) -> state`` (``noise`` shape
    ``(noise_size,)``, ``dt`` [s] > 0); ``velocity(state, params, ...)`` evaluates the disturbance (for the
    current: ``(v_c_n, a_c_n)`` in NED; for the wind: the ENU wind velocity at time ``t``).
    """

    noise_size: int

    def init(self, params: P) -> S: ...

    def step(self, state: S, params: P, dt: Any, noise: Array, **kwargs: Any) -> S: ...

    def velocity(self, state: S, params: P, *args: Any) -> Any: ...


class DisturbanceFunctions(NamedTuple):
    """A module's functions bundled so that it satisfies :class:`StochasticDisturbance`."""

    noise_size: int
    init: Any
    step: Any
    velocity: Any


def check_dt(dt: Any) -> None:
    """Raise ValueError unless ``dt`` is a positive finite scalar (skipped for tracers)."""
    if is_tracer(dt):
        return
    try:
        v = float(np.asarray(dt))
    except (TypeError, ValueError):
        raise ValueError(f"dt must be a positive scalar time step [s], got {dt!r}") from None
    if not np.isfinite(v) or v <= 0:
        raise ValueError(f"dt must be a positive finite time step [s], got {v:g}")


def check_noise(noise: Any, size: int) -> Array:
    """Validate a standard-normal sample vector of shape ``(size,)``."""
    return check_array("noise", noise, (size,))


@params_dataclass
class ConstantWrenchParams:
    """Constant external force/torque (e.g. a tether pull, a payload offset, a steady wind load).

    ``force`` [N] and ``torque`` [N m] are expressed in ``frame`` ("world": NED for marine / ENU for
    quadcopters, rotated into the body with R(q)^T; "body": FRD / FLU). It acts from ``start_time`` [s] on
    (-inf: always). Default: no disturbance.
    """

    force: Any = (0.0, 0.0, 0.0)  # [N]
    torque: Any = (0.0, 0.0, 0.0)  # [N m]
    start_time: Any = float("-inf")  # [s]
    frame: str = static_field("world")

    def validate(self) -> None:
        for name in ("force", "torque"):
            a = np.asarray(getattr(self, name), dtype=np.float64)
            if a.shape != (3,) or not np.all(np.isfinite(a)):
                raise ValueError(f"parameter {name} must be a finite 3-vector, got {a.tolist()}")
        if np.isnan(np.asarray(self.start_time, dtype=np.float64)):
            raise ValueError("parameter start_time must not be NaN")
        if self.frame not in ("world", "body"):
            raise ValueError(f"parameter frame must be 'world' or 'body', got {self.frame!r}")


def constant_wrench(params: ConstantWrenchParams, q: Array, t: Any = 0.0) -> Array:
    """Body-frame generalized force ``[F (3) N, M (3) N m]`` of a constant disturbance at time ``t`` [s].

    ``q`` is the scalar-first attitude quaternion (``v_world = R(q) v_body``). A world-frame torque is rotated
    like the force (it is a free vector; the force acts at the body origin).
    """
    q = check_array("q", q, (4,))
    xp = namespace(params, q, t)
    f = xp.asarray(params.force)
    m = xp.asarray(params.torque)
    if params.frame == "world":
        Rt = quat_to_rotmat(q).T
        f = Rt @ f
        m = Rt @ m
    on = xp.where(xp.asarray(t) >= params.start_time, 1.0, 0.0)
    return on * xp.concatenate([f, m])

"""Fixed-step integrators for ``x_dot = f(x, *args)``.

RK4 (classical Runge-Kutta, global error O(dt^4)) is the default for every vehicle. States that hold a unit
quaternion pass ``normalize`` (a function projecting the state back onto the constraint manifold) which is
applied after each full step, not inside the stages, so the 4th-order accuracy is kept.

A state is an array or a tuple of arrays (the components of a model written on scalars, which batch under
``jax.vmap`` as contiguous (N,) arrays); tuples are combined component by component with the same arithmetic.
"""

from __future__ import annotations

from typing import Any, Callable

from sixdof.dynamics.backend import Array

Derivative = Callable[..., Array]

__all__ = ["euler_step", "rk4_step", "integrate"]


def _axpy(x: Any, a: Any, k: Any) -> Any:
    """x + a k for an array or a tuple of arrays."""
    if isinstance(x, tuple):
        return tuple(xi + a * ki for xi, ki in zip(x, k))
    return x + a * k


def euler_step(f: Derivative, x: Any, dt: float, *args: Any) -> Any:
    """Explicit Euler step (first order; for tests and comparisons only)."""
    return _axpy(x, dt, f(x, *args))


def rk4_step(f: Derivative, x: Any, dt: float, *args: Any) -> Any:
    """One classical RK4 step of size ``dt`` with ``args`` held constant (zero-order hold on inputs)."""
    k1 = f(x, *args)
    k2 = f(_axpy(x, 0.5 * dt, k1), *args)
    k3 = f(_axpy(x, 0.5 * dt, k2), *args)
    k4 = f(_axpy(x, dt, k3), *args)
    if isinstance(x, tuple):
        return tuple(xi + (dt / 6.0) * (a + 2.0 * b + 2.0 * c + d) for xi, a, b, c, d in zip(x, k1, k2, k3, k4))
    return x + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def integrate(
    f: Derivative,
    x: Any,
    dt: float,
    *args: Any,
    substeps: int = 1,
    method: str = "rk4",
    normalize: Callable[[Any], Any] | None = None,
) -> Any:
    """Advance ``x`` by ``dt`` using ``substeps`` equal steps of ``method`` ("rk4" or "euler")."""
    if substeps < 1:
        raise ValueError(f"substeps must be >= 1, got {substeps}")
    step = {"rk4": rk4_step, "euler": euler_step}.get(method)
    if step is None:
        raise ValueError(f"unknown integration method {method!r}; use 'rk4' or 'euler'")
    h = dt / substeps
    for _ in range(substeps):
        x = step(f, x, h, *args)
        if normalize is not None:
            x = normalize(x)
    return x

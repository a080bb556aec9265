"""Fixed-step integrators for ``x_dot = f(x, *args)``.

RK4 (classical Runge-Kutta, global error O(dt^4)) is the default for every vehicle. States that hold a unit
quaternion pass ``normalize`` (a function projecting the state back onto the constraint manifold) which is
applied after each full step, not inside the stages, so the 4th-order accuracy is kept.

A state is an array or a tuple of arrays (the components of a model written on scalars, which batch under
``jax.vmap`` as contiguous (N,) arrays); tuples are combined component by component with the same arithmetic.

Inputs that vary over a step (an actuator lag's output, known exactly at any time of the step) are passed as
the arguments at the stage times: ``args`` at t, ``args_mid`` at t + dt/2, ``args_end`` at t + dt. RK4 then
stays 4th order for a smooth input, where holding one sample over the step is only 1st order.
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


def rk4_step(f: Derivative, x: Any, dt: float, *args: Any, args_mid: tuple | None = None,
             args_end: tuple | None = None) -> Any:
    """One classical RK4 step of size ``dt``: ``args`` held constant (zero-order hold on inputs), or, with
    ``args_mid`` / ``args_end``, the arguments at t + dt/2 (stages 2 and 3) and t + dt (stage 4)."""
    mid = args if args_mid is None else args_mid
    end = args if args_end is None else args_end
    k1 = f(x, *args)
    k2 = f(_axpy(x, 0.5 * dt, k1), *mid)
    k3 = f(_axpy(x, 0.5 * dt, k2), *mid)
    k4 = f(_axpy(x, dt, k3), *end)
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
    args_mid: tuple | None = None,
    args_end: tuple | None = None,
) -> Any:
    """Advance ``x`` by ``dt`` using ``substeps`` equal steps of ``method`` ("rk4" or "euler").

    ``args_mid`` / ``args_end``: the arguments at t + dt/2 and t + dt for inputs that vary over the step (RK4 with
    ``substeps = 1`` only; Euler uses ``args``)."""
    if substeps < 1:
        raise ValueError(f"substeps must be >= 1, got {substeps}")
    varying = args_mid is not None or args_end is not None
    if varying and (substeps != 1 or method != "rk4"):
        raise ValueError(f"inputs at the stage times (args_mid/args_end) need method='rk4' and substeps=1, "
                         f"got method={method!r}, substeps={substeps}")
    step = {"rk4": rk4_step, "euler": euler_step}.get(method)
    if step is None:
        raise ValueError(f"unknown integration method {method!r}; use 'rk4' or 'euler'")
    h = dt / substeps
    for _ in range(substeps):
        x = rk4_step(f, x, h, *args, args_mid=args_mid, args_end=args_end) if varying else step(f, x, h, *args)
        if normalize is not None:
            x = normalize(x)
    return x

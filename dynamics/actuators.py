"""Actuator models: delay, dead zone, saturation, rate-limited first-order lag and effectiveness gain.

Every function is vectorised over ``n`` channels (thrusters, motors, fins ...), written once for numpy and
JAX (``jit``/``vmap``/``grad`` safe: no Python branching on values, no in-place updates) and deterministic.
Units are those of the command (N, rad, rad/s, PWM ...); rates are in unit/s, times in s.

Signal chain of one :func:`actuator_step` (command ``u_k`` held constant over the step, zero-order hold)::

    u_k --> delay (k steps) --> dead zone --> saturation --> rate-limited lag --> gain --> output
            buffer             d            [u_min, u_max]   tau, rate_limit     g

1. **Transport delay** of ``delay_steps`` samples: the command issued ``k`` steps ago is used. The pending
   commands live in a fixed-size FIFO ``(k, n)`` carried in the state; ``k`` is static (shapes under ``jit``).
2. **Dead zone** of half-width ``d`` >= 0, *shifted* (continuous) form: ``u - clip(u, -d, d)``, i.e. zero for
   ``|u| <= d`` and ``u - d sign(u)`` outside, so the output is continuous in ``u`` (no jump at ``|u| = d``).
3. **Saturation** ``clip(u, u_min, u_max)`` (bounds may be +-inf).
4. **Rate-limited first-order lag**, the continuous-time servo model ``y_dot = clip((u - y)/tau, -R, R)``
   (first-order lag whose slew rate saturates at ``R = rate_limit`` [unit/s]). It is integrated *exactly* over
   the step for the held input: while ``|u - y| > R tau`` the output ramps at ``R``, afterwards it decays as
   ``exp(-t/tau)``. With no rate limit this is the exact discretisation
   ``y_{k+1} = u + (y_k - u) exp(-dt/tau)``, which is stable and non-overshooting for any ``dt`` (also
   ``dt >> tau``). Because ``y`` moves monotonically towards the (saturated) input within a step, the output
   never leaves ``[u_min, u_max]`` (if it starts inside) and ``|y_{k+1} - y_k| <= R dt`` always.
   With ``lag=False`` (static) the lag is removed (the ``tau -> 0`` limit) and only the rate limiter remains:
   ``y_{k+1} = y_k + clip(u - y_k, -R dt, R dt)``; ``tau`` is then unused but must still be positive.
5. **Gain** (effectiveness, for faults): 1 = healthy, 0.5 = half effectiveness, 0 = failed. It scales the
   output (so also its bounds and slew rate).

The state holds the actuator position ``y`` *before* the gain. References: first-order servo with rate
limit as in B. L. Stevens, F. L. Lewis, E. N. Johnson, *Aircraft Control and Simulation*, 3rd ed., Wiley 2016
(actuator models with position and rate limits); exact zero-order-hold sampling of a first-order system:
K. J. Astrom, B. Wittenmark, *Computer-Controlled Systems*, 3rd ed., Prentice Hall 1997, Ch. 2.
"""

from __future__ import annotations

from typing import Any, NamedTuple, Protocol

import numpy as np

from sixdof.dynamics.backend import Array, check_array, is_tracer, namespace
from sixdof.dynamics.params import params_dataclass, static_field

__all__ = [
    "ActuatorParams",
    "ActuatorState",
    "ActuatorModel",
    "FIRST_ORDER_ACTUATOR",
    "actuator_init",
    "actuator_step",
    "actuator_stage_outputs",
    "stage_mean",
    "check_actuator_sampling",
    "ACTUATOR_SAMPLINGS",
]

#: How an env feeds an actuator's output to the RK4 step of each substep (see :func:`actuator_stage_outputs`):
#: "stages" (the exact output at the RK4 stage times t, t + h/2, t + h) or "end" (the end-of-substep output held
#: over the substep, first order in h; the scheme of the envs before the stage sampling).
ACTUATOR_SAMPLINGS = ("stages", "end")

_ARRAY_FIELDS = ("tau", "rate_limit", "u_min", "u_max", "dead_zone", "gain")


def _bad(name: str, value: Any, why: str) -> ValueError:
    a = np.asarray(value)
    return ValueError(f"parameter {name} {why}, got {a.tolist()}")


@params_dataclass
class ActuatorParams:
    """Per-channel actuator parameters (each array field is a scalar or shape ``(n,)``; scalars broadcast).

    No default parameter set is implied: ``tau`` must be given; the other defaults make the corresponding
    element transparent (no rate limit, no saturation, no dead zone, healthy gain, no delay).
    """

    tau: Any  # first-order lag time constant [s], > 0 (used when lag=True)
    rate_limit: Any = float("inf")  # max |y_dot| [unit/s], > 0 (inf: none)
    u_min: Any = float("-inf")  # lower saturation [unit]
    u_max: Any = float("inf")  # upper saturation [unit], >= u_min
    dead_zone: Any = 0.0  # dead-zone half-width d [unit], >= 0 (shifted/continuous form)
    gain: Any = 1.0  # effectiveness: 1 healthy, 0.5 half, 0 failed; >= 0
    delay_steps: int = static_field(0)  # pure transport delay [samples], >= 0
    lag: bool = static_field(True)  # False: no first-order lag (pure rate limiter)

    def __post_init__(self) -> None:
        vals = [getattr(self, n) for n in _ARRAY_FIELDS]
        if any(is_tracer(v) for v in vals) or any(v is None or type(v) is object for v in vals):
            return  # built by JAX internals; leave leaves untouched
        arrs = []
        for n, v in zip(_ARRAY_FIELDS, vals):
            try:
                a = np.asarray(v, dtype=np.float64)
            except (TypeError, ValueError) as exc:
                raise ValueError(f"parameter {n} must be numeric: {exc}") from None
            if a.ndim > 1:
                raise ValueError(f"parameter {n} must be a scalar or a 1-D per-channel array, got shape {a.shape}")
            arrs.append(a)
        try:
            b = np.broadcast_arrays(*[np.atleast_1d(a) for a in arrs])
        except ValueError:
            shapes = {n: a.shape for n, a in zip(_ARRAY_FIELDS, arrs)}
            raise ValueError(f"per-channel parameters have incompatible shapes {shapes}") from None
        for n, a in zip(_ARRAY_FIELDS, b):
            a = np.array(a, dtype=np.float64)
            a.setflags(write=False)
            object.__setattr__(self, n, a)

    @property
    def n_channels(self) -> int:
        return int(np.shape(self.tau)[0])

    def validate(self) -> None:
        tau = np.asarray(self.tau)
        if not np.all(np.isfinite(tau)) or np.any(tau <= 0):
            raise _bad("tau", tau, "must be positive and finite [s] (use lag=False to remove the lag)")
        rl = np.asarray(self.rate_limit)
        if np.any(np.isnan(rl)) or np.any(rl <= 0):
            raise _bad("rate_limit", rl, "must be positive [unit/s] (inf for no limit)")
        lo, hi = np.asarray(self.u_min), np.asarray(self.u_max)
        if np.any(np.isnan(lo)) or np.any(np.isnan(hi)):
            raise ValueError("parameters u_min/u_max must not be NaN")
        if np.any(lo > hi):
            raise ValueError(f"parameter u_min must be <= u_max, got u_min={lo.tolist()} > u_max={hi.tolist()}")
        dz = np.asarray(self.dead_zone)
        if not np.all(np.isfinite(dz)) or np.any(dz < 0):
            raise _bad("dead_zone", dz, "must be non-negative and finite [unit] (half-width)")
        g = np.asarray(self.gain)
        if not np.all(np.isfinite(g)) or np.any(g < 0):
            raise _bad("gain", g, "must be non-negative and finite (1 healthy, 0 failed)")
        k = self.delay_steps
        if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or k < 0:
            raise ValueError(f"parameter delay_steps must be a non-negative int [samples], got {k!r}")
        if not isinstance(self.lag, (bool, np.bool_)):
            raise ValueError(f"parameter lag must be a bool, got {self.lag!r}")


class ActuatorState(NamedTuple):
    """Actuator state (a pytree).

    ``output``: actuator position ``y`` *before* the gain, shape ``(n,)`` [unit].
    ``buffer``: pending (not yet applied) commands, oldest first, shape ``(delay_steps, n)`` [unit].
    """

    output: Array
    buffer: Array


class ActuatorModel(Protocol):
    """Interface of an actuator component (see :data:`FIRST_ORDER_ACTUATOR`). Deterministic: no noise."""

    def init(self, params: Any, initial_output: Array, initial_command: Array | None = None) -> Any: ...

    def step(self, state: Any, command: Array, params: Any, dt: Any) -> tuple[Any, Array]: ...


def _check_dt(dt: Any) -> None:
    if is_tracer(dt):
        return
    try:
        v = float(np.asarray(dt))
    except (TypeError, ValueError):
        raise ValueError(f"dt must be a positive scalar time step [s], got {dt!r}") from None
    if not np.isfinite(v) or v <= 0:
        raise ValueError(f"dt must be a positive finite time step [s], got {v:g}")


def actuator_init(
    params: ActuatorParams, initial_output: Array = 0.0, initial_command: Array | None = None
) -> ActuatorState:
    """Steady initial state.

    ``initial_output`` is the actuator position before the gain (scalar or ``(n,)``, inside ``[u_min, u_max]``);
    the delay buffer is filled with ``initial_command`` (default: ``initial_output``), i.e. the history before
    t = 0 is assumed constant.
    """
    n = params.n_channels
    xp = namespace(initial_output, initial_command)
    y0 = xp.broadcast_to(xp.asarray(initial_output, dtype=float), (n,))
    y0 = check_array("initial_output", y0, (n,))
    if not is_tracer(y0) and not is_tracer(params.u_min) and not is_tracer(params.u_max):
        a = np.asarray(y0)
        if np.any(a < np.asarray(params.u_min)) or np.any(a > np.asarray(params.u_max)):
            raise ValueError(f"initial_output {a.tolist()} is outside [u_min, u_max]")
    if initial_command is None:
        c0 = y0
    else:
        c0 = check_array("initial_command", xp.broadcast_to(xp.asarray(initial_command, dtype=float), (n,)), (n,))
    buf = xp.broadcast_to(c0[None, :], (params.delay_steps, n)) * 1.0
    return ActuatorState(output=y0 * 1.0, buffer=buf)


def _rate_limited_lag(xp: Any, y: Array, u: Array, tau: Array, rate: Array, dt: Any, lag: bool) -> Array:
    """Exact solution over ``dt`` of ``y_dot = clip((u - y)/tau, -R, R)`` with ``u`` held (see module doc)."""
    e = u - y
    if not lag:
        step = rate * dt
        return u - (e - xp.clip(e, -step, step))
    ae = xp.abs(e)
    s = xp.sign(e)
    finite = xp.isfinite(rate)
    R = xp.where(finite, rate, 1.0)  # safe values: the unselected branches stay finite (grad safe)
    Rt = xp.where(finite, rate * tau, 0.0)  # |e| at which the slew limit releases [unit]
    ramp = finite & (ae > Rt)
    t1 = (ae - Rt) / R  # duration of the slew-limited ramp [s]
    t1c = xp.clip(t1, 0.0, dt)
    e_ramp_only = e - s * R * dt  # ramp lasts the whole step
    e_ramp_then_decay = s * Rt * xp.exp(-(dt - t1c) / tau)
    e_decay = e * xp.exp(-dt / tau)
    e_new = xp.where(ramp, xp.where(t1 >= dt, e_ramp_only, e_ramp_then_decay), e_decay)
    return u - e_new


def actuator_step(state: ActuatorState, command: Array, params: ActuatorParams, dt: Any) -> tuple[ActuatorState, Array]:
    """Advance all channels by ``dt`` [s] with ``command`` ``(n,)`` held over the step.

    Returns ``(new_state, output)`` where ``output = gain * y(t + dt)`` ``(n,)`` is the effective actuator
    output at the end of the step (see the module docstring for the order of operations).
    """
    _check_dt(dt)
    xp, u, new_buf = _lag_input(state, command, params, dt)
    y = _rate_limited_lag(xp, state.output, u, params.tau, params.rate_limit, dt, params.lag)
    return ActuatorState(output=y, buffer=new_buf), params.gain * y


def _lag_input(state: ActuatorState, command: Array, params: ActuatorParams, dt: Any) -> tuple[Any, Array, Array]:
    """(namespace, the lag's input u held over the step, the new delay buffer): the command after the delay,
    the dead zone and the saturation."""
    n = params.n_channels
    k = params.delay_steps
    command = check_array("command", command, (n,))
    xp = namespace(state, command, params, dt)
    buf = state.buffer
    if tuple(buf.shape) != (k, n):
        raise ValueError(f"state.buffer must have shape {(k, n)}, got {tuple(buf.shape)}")
    if k > 0:
        u = buf[0]
        new_buf = xp.concatenate([buf[1:], command[None, :]], axis=0)
    else:
        u = command
        new_buf = buf
    d = params.dead_zone
    u = u - xp.clip(u, -d, d)  # shifted dead zone: continuous, zero inside |u| <= d
    return xp, xp.clip(u, params.u_min, params.u_max), new_buf


def check_actuator_sampling(sampling: Any) -> None:
    """Raise a ValueError naming ``sampling`` unless it is one of :data:`ACTUATOR_SAMPLINGS`."""
    if sampling not in ACTUATOR_SAMPLINGS:
        raise ValueError(f"actuator_sampling must be one of {ACTUATOR_SAMPLINGS}, got {sampling!r}")


def actuator_stage_outputs(state: ActuatorState, command: Array, params: ActuatorParams, dt: Any,
                           sampling: str = "stages") -> tuple[ActuatorState, Array, Array | None, Array | None]:
    """``(new_state, y_0, y_mid, y_end)``: the effective outputs (gain applied) at t, t + dt/2 and t + dt of one
    :func:`actuator_step` over ``dt`` [s], for an RK4 step that evaluates its stages at those times.

    The lag is solved exactly for any elapsed time, so these are the true outputs at the stage times and the
    RK4 step stays 4th order in dt; holding one sample over the step (``sampling="end"``: ``y_0`` is then the
    end-of-step output and ``y_mid`` = ``y_end`` = None) is only 1st order. ``y_0`` is the output just after t:
    the state's output, except for a static actuator (``lag=False``) without a rate limit, which jumps to its
    input at once."""
    check_actuator_sampling(sampling)
    if sampling == "end":
        new_state, y_end = actuator_step(state, command, params, dt)
        return new_state, y_end, None, None
    _check_dt(dt)
    xp, u, new_buf = _lag_input(state, command, params, dt)  # one input, the lag solved at dt/2 and dt

    def lag(t: Any) -> Array:
        return _rate_limited_lag(xp, state.output, u, params.tau, params.rate_limit, t, params.lag)

    y = lag(dt)
    new_state, y_mid, y_end = ActuatorState(output=y, buffer=new_buf), params.gain * lag(0.5 * dt), params.gain * y
    y_0 = params.gain * state.output
    if not params.lag:  # a pure rate limiter follows its input at once (y(0+) = y_end) when it has no limit
        y_0 = xp.where(xp.isfinite(params.rate_limit), y_0, y_end)
    return new_state, y_0, y_mid, y_end


def stage_mean(fn: Any, y_0: Array, y_mid: Array | None, y_end: Array | None) -> Array:
    """Mean of ``fn(y(t))`` over a step from the outputs of :func:`actuator_stage_outputs`: Simpson's rule
    ``(f_0 + 4 f_mid + f_end) / 6`` (the RK4 weights), or ``fn(y_0)`` for a held output."""
    if y_mid is None or y_end is None:
        return fn(y_0)
    return (fn(y_0) + 4.0 * fn(y_mid) + fn(y_end)) / 6.0


class _ActuatorFunctions(NamedTuple):
    init: Any
    step: Any


#: The actuator model of this module bundled as an :class:`ActuatorModel`.
FIRST_ORDER_ACTUATOR: ActuatorModel = _ActuatorFunctions(init=actuator_init, step=actuator_step)


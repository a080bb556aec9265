"""Shared sensor machinery: the :class:`Sensor` protocol and the output *channel* every sensor passes through.

API convention (every module in :mod:`sixdof.dynamics.sensors` follows it)::

    params = XParams(...)                                  # @params_dataclass, validated on construction
    state  = x_init(params, noise0)                        # noise0: (x_init_noise_size(params),) std normals or None
    state, meas, valid = x_step(state, *truth, params, dt, noise, uniform)
    # noise:   (x_noise_size(params),)  standard-normal samples drawn by the caller
    # uniform: (x_uniform_size(params),) U[0, 1) samples drawn by the caller (1 for every sensor: the dropout draw)

``X`` (e.g. :data:`sixdof.dynamics.sensors.imu.IMU`) bundles these functions as a :class:`SensorModel`, which
satisfies the :class:`Sensor` protocol. All functions are pure (no in-place updates, no randomness, no Python
branching on array values), accept numpy or JAX inputs and work under ``jax.jit``/``jax.vmap``/``lax.scan``.
Noise is only ever added to the *measurement*; the vehicle state passed in as truth is never touched, and the
sensor state holds only the sensor's own stochastic processes (biases, drifts) and the channel memory.

Output channel (applied to the raw measurement vector of any sensor, in this order):

1. **Faults** (time ``t`` since reset, seconds): a *bias-step* fault adds ``bias_step`` for ``t >= bias_step_time``;
   a *stuck-at* fault freezes the raw output for ``t >= stuck_time`` at the last raw value before the fault
   (``stuck_mode="hold"``) or at ``stuck_value`` (``stuck_mode="value"``). Faults are silent: ``valid`` stays 1.
2. **Own rate** (sample-and-hold): a phase accumulator ``phi`` counts elapsed sample periods; a sample is taken on
   every step that starts with ``phi >= 1`` (then ``phi -= 1``), and ``phi += min(f_s dt, 1)`` after each step.
   A 10 Hz sensor in a 100 Hz loop thus samples exactly every 10 steps (the first on step 0 for the default
   ``start_phase = 1``); between samples the output holds. ``rate_hz = inf`` (default) samples every step.
3. **Dropout**: a sample is lost with probability ``dropout_prob`` (Bernoulli, from the caller's uniform draw
   ``u < p``), or when the sensor reports its raw sample invalid (e.g. DVL without bottom lock). A lost sample
   leaves the output at its last value and sets ``valid = 0`` until the next good sample.
4. **Latency**: a static shift buffer of ``latency_steps`` loop steps delays (value, valid); during the first
   ``latency_steps`` steps the output is 0 with ``valid = 0``.

``valid`` is a float 0./1. scalar. ``state.channel.fresh`` is 1 on the step a new good sample reaches the output.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Callable, NamedTuple, Protocol, runtime_checkable

import numpy as np

from sixdof.dynamics.backend import Array, check_array, is_jax, is_tracer, namespace, stack
from sixdof.dynamics.params import params_dataclass, static_field

__all__ = [
    "UNIFORM_SIZE",
    "PHASE_TOL",
    "Sensor",
    "SensorModel",
    "ChannelParams",
    "ChannelState",
    "channel_init",
    "channel_step",
    "sample_interval",
    "latency_steps",
    "check_dt",
    "constant_size",
    "check_samples",
    "init_samples",
    "require_in_range",
    "require_positive_or_inf",
    "require_nonnegative_or_inf",
    "simulate",
]

UNIFORM_SIZE = 1  # every sensor step consumes exactly one U[0,1) sample (the channel's dropout draw)
PHASE_TOL = 1e-6  # tolerance (fraction of a sample period) of the sample clock against float round-off


# ----------------------------------------------------------------------------------------------------------
# validation helpers (concrete values only; they never see tracers because params validate() skips them)
# ----------------------------------------------------------------------------------------------------------
def _fmt(v: Any) -> str:
    a = np.asarray(v, dtype=np.float64)
    return str(a.tolist()) if a.ndim else f"{float(a):g}"


def require_in_range(name: str, value: Any, lo: float, hi: float, unit: str = "") -> None:
    """Raise ValueError unless every element of ``value`` lies in the closed interval [lo, hi]."""
    a = np.asarray(value, dtype=np.float64)
    if not np.all(np.isfinite(a)) or np.any(a < lo) or np.any(a > hi):
        u = f" [{unit}]" if unit else ""
        raise ValueError(f"parameter {name} must lie in [{lo:g}, {hi:g}]{u}, got {_fmt(value)}")


def require_positive_or_inf(name: str, value: Any, unit: str = "") -> None:
    """Raise ValueError unless every element is > 0 (``+inf`` allowed, NaN not)."""
    a = np.asarray(value, dtype=np.float64)
    if np.any(np.isnan(a)) or np.any(a <= 0):
        u = f" [{unit}]" if unit else ""
        raise ValueError(f"parameter {name} must be positive (inf allowed){u}, got {_fmt(value)}")


def require_nonnegative_or_inf(name: str, value: Any, unit: str = "") -> None:
    """Raise ValueError unless every element is >= 0 (``+inf`` allowed, NaN not)."""
    a = np.asarray(value, dtype=np.float64)
    if np.any(np.isnan(a)) or np.any(a < 0):
        u = f" [{unit}]" if unit else ""
        raise ValueError(f"parameter {name} must be non-negative (inf allowed){u}, got {_fmt(value)}")


def constant_size(n: int, doc: str = "") -> Callable[..., int]:
    """A ``*_noise_size`` / ``*_uniform_size`` function for a sensor whose sample count does not depend on params."""

    def size(params: Any = None) -> int:
        return n

    size.__doc__ = doc or f"Samples per call: {n} (independent of the parameters)."
    return size


def check_dt(dt: Any) -> Any:
    """Validate the loop time step [s]: a positive finite scalar (only the shape is checked under jit)."""
    if is_jax(dt):
        if tuple(dt.shape) != ():
            raise ValueError(f"dt must be a scalar, got shape {tuple(dt.shape)}")
        if not is_tracer(dt) and not float(dt) > 0:
            raise ValueError(f"dt must be positive, got {float(dt):g}")
        return dt
    a = np.asarray(dt, dtype=np.float64)
    if a.shape != ():
        raise ValueError(f"dt must be a scalar, got shape {a.shape}")
    if not np.isfinite(a) or a <= 0:
        raise ValueError(f"dt must be positive and finite, got {float(a):g}")
    return dt


def check_samples(noise: Any, n_noise: int, uniform: Any, n_uniform: int = UNIFORM_SIZE) -> tuple[Array, Array]:
    """Check the caller's per-step sample arrays: ``noise`` (n_noise,) std normals, ``uniform`` (n_uniform,)."""
    return check_array("noise", noise, (n_noise,)), check_array("uniform", uniform, (n_uniform,))


def init_samples(noise: Any, n: int) -> Array:
    """Reset samples: ``None`` means all zeros (no turn-on bias / drift), otherwise shape (n,) is required."""
    if noise is None:
        return np.zeros(n)
    return check_array("noise", noise, (n,))


# ----------------------------------------------------------------------------------------------------------
# channel: faults, own rate, dropout, latency
# ----------------------------------------------------------------------------------------------------------
@params_dataclass
class ChannelParams:
    """Output-channel settings common to all sensors (see the module docstring for the pipeline)."""

    rate_hz: float = math.inf  # sensor output rate f_s [Hz]; inf = a new sample every loop step
    start_phase: float = 1.0  # fraction of a sample period elapsed at reset; 1 = first sample on the first step
    latency_steps: int = static_field(0)  # fixed transport delay [loop steps] (static: sets the buffer length)
    dropout_prob: float = 0.0  # Bernoulli probability that a sample is lost [-]
    stuck_time: float = math.inf  # stuck-at fault onset, time since reset [s]; inf = never
    stuck_mode: str = static_field("hold")  # "hold": freeze at the last pre-fault value; "value": at stuck_value
    stuck_value: Any = 0.0  # stuck-at output (broadcast to the measurement shape) for stuck_mode="value"
    bias_step_time: float = math.inf  # bias-step fault onset [s]; inf = never
    bias_step: Any = 0.0  # bias added after the onset, in the measurement's units (broadcast)

    def validate(self) -> None:
        require_positive_or_inf("rate_hz", self.rate_hz, "Hz")
        require_in_range("start_phase", self.start_phase, 0.0, 1.0)
        if not isinstance(self.latency_steps, (int, np.integer)) or isinstance(self.latency_steps, bool) \
                or self.latency_steps < 0:
            raise ValueError(f"parameter latency_steps must be a non-negative int, got {self.latency_steps!r}")
        require_in_range("dropout_prob", self.dropout_prob, 0.0, 1.0)
        require_nonnegative_or_inf("stuck_time", self.stuck_time, "s")
        require_nonnegative_or_inf("bias_step_time", self.bias_step_time, "s")
        if self.stuck_mode not in ("hold", "value"):
            raise ValueError(f"parameter stuck_mode must be 'hold' or 'value', got {self.stuck_mode!r}")
        for n in ("stuck_value", "bias_step"):
            if not np.all(np.isfinite(np.asarray(getattr(self, n), dtype=np.float64))):
                raise ValueError(f"parameter {n} must be finite, got {_fmt(getattr(self, n))}")


class ChannelState(NamedTuple):
    """Channel memory (a pytree). Shapes for a measurement of shape ``m`` and latency ``k``."""

    t: Array  # () time since reset [s] at the start of the next step
    phase: Array  # () sample-clock phase in sample periods (a sample is due when >= 1)
    held: Array  # m  last good sample (sample-and-hold value, before the delay line)
    held_valid: Array  # () validity of ``held``
    stuck_mem: Array  # m  last raw value before the stuck-at onset
    stuck_valid: Array  # () raw validity before the stuck-at onset
    buffer: Array  # (k, *m) delay line of held values, oldest first
    buffer_flags: Array  # (k, 2) delay line of [valid, fresh]
    fresh: Array  # () 1 on the step a new good sample reached the output


def channel_init(params: ChannelParams, shape: tuple[int, ...]) -> ChannelState:
    """Reset channel memory for a measurement of ``shape``: output 0, ``valid`` 0 until the first sample."""
    k = int(params.latency_steps)
    z = np.zeros(shape)
    phase = namespace(params).asarray(params.start_phase, dtype=float) * 1.0  # traced under jit when params are
    return ChannelState(
        t=np.zeros(()),
        phase=phase,
        held=z,
        held_valid=np.zeros(()),
        stuck_mem=z,
        stuck_valid=np.zeros(()),
        buffer=np.zeros((k,) + tuple(shape)),
        buffer_flags=np.zeros((k, 2)),
        fresh=np.zeros(()),
    )


def sample_interval(params: ChannelParams, dt: Any) -> Array:
    """Effective sample interval ``max(dt, 1/f_s)`` [s] (used to discretise white-noise densities)."""
    xp = namespace(params, dt)
    return xp.maximum(dt, 1.0 / xp.asarray(params.rate_hz, dtype=float))


def latency_steps(latency_s: float, dt: float) -> int:
    """Nearest whole number of loop steps for a latency in seconds (for ``ChannelParams.latency_steps``)."""
    if latency_s < 0 or dt <= 0:
        raise ValueError(f"latency_s must be >= 0 and dt > 0, got latency_s={latency_s}, dt={dt}")
    return int(round(latency_s / dt))


def channel_step(
    cs: ChannelState,
    raw: Array,
    params: ChannelParams,
    dt: Any,
    u: Array,
    raw_valid: Array = 1.0,
) -> tuple[ChannelState, Array, Array]:
    """Pass one raw sample through faults, sample-and-hold, dropout and latency.

    ``raw``: raw measurement (any shape, the one given to :func:`channel_init`); ``u``: one U[0,1) sample;
    ``raw_valid``: the sensor's own validity flag for this raw sample (1. or 0.). Returns
    ``(new_state, output, valid)``.
    """
    xp = namespace(cs, raw, params, dt, u, raw_valid)
    raw_valid = xp.asarray(raw_valid, dtype=float) * xp.ones(())
    t = cs.t

    # 1. faults (functions of the time since reset only)
    raw = raw + xp.where(t >= params.bias_step_time, 1.0, 0.0) * params.bias_step
    stuck_on = t >= params.stuck_time
    stuck_mem = xp.where(stuck_on, cs.stuck_mem, raw)
    stuck_valid = xp.where(stuck_on, cs.stuck_valid, raw_valid)
    stuck_out = stuck_mem if params.stuck_mode == "hold" else xp.zeros_like(raw) + params.stuck_value
    raw = xp.where(stuck_on, stuck_out, raw)
    raw_valid = xp.where(stuck_on, stuck_valid, raw_valid)

    # 2. own rate: phase accumulator (in sample periods); sample on the steps where it has reached 1
    n_ticks = xp.floor(cs.phase + PHASE_TOL)
    tick = n_ticks >= 1.0
    phase = cs.phase - n_ticks + xp.minimum(dt * xp.asarray(params.rate_hz, dtype=float), 1.0)

    # 3. dropout (caller's uniform draw) and the sensor's own invalid flag
    accept = tick & (u >= params.dropout_prob) & (raw_valid > 0.5)
    held = xp.where(accept, raw, cs.held)
    held_valid = xp.where(tick, xp.where(accept, 1.0, 0.0), cs.held_valid)
    fresh_now = xp.where(accept, 1.0, 0.0)

    # 4. latency: static-length shift register
    k = int(params.latency_steps)
    if k == 0:
        out, valid, fresh = held, held_valid, fresh_now
        buffer, buffer_flags = cs.buffer, cs.buffer_flags
    else:
        out, valid, fresh = cs.buffer[0], cs.buffer_flags[0, 0], cs.buffer_flags[0, 1]
        buffer = xp.concatenate([cs.buffer[1:], held[None]], axis=0)
        buffer_flags = xp.concatenate([cs.buffer_flags[1:], stack(xp, [held_valid, fresh_now])[None]], axis=0)

    new = ChannelState(
        t=t + dt,
        phase=phase,
        held=held,
        held_valid=held_valid,
        stuck_mem=stuck_mem,
        stuck_valid=stuck_valid,
        buffer=buffer,
        buffer_flags=buffer_flags,
        fresh=fresh,
    )
    return new, out, valid


# ----------------------------------------------------------------------------------------------------------
# protocol
# ----------------------------------------------------------------------------------------------------------
@runtime_checkable
class Sensor(Protocol):
    """What every sensor model provides (module-level functions bundled in a :class:`SensorModel`).

    * ``init(params, noise=None) -> state``: reset; ``noise`` holds ``init_noise_size(params)`` std normals
      (turn-on biases, initial drifts) or ``None`` for zeros.
    * ``step(state, *truth, params, dt, noise, uniform) -> (state, measurement, valid)``: one loop step of
      ``dt`` seconds; ``truth`` are the true quantities named in ``truth_names``; ``noise`` has
      ``noise_size(params)`` std normals, ``uniform`` has ``uniform_size(params)`` U[0,1) samples.
    * ``measurement_shape``: shape of ``measurement``; ``valid`` is a float scalar (1. valid, 0. not).
    """

    name: str
    truth_names: tuple[str, ...]
    measurement_shape: tuple[int, ...]

    def init(self, params: Any, noise: Array | None = None) -> Any: ...

    def step(self, state: Any, *args: Any) -> tuple[Any, Array, Array]: ...

    def noise_size(self, params: Any) -> int: ...

    def init_noise_size(self, params: Any) -> int: ...

    def uniform_size(self, params: Any) -> int: ...

    def default_params(self) -> Any: ...


@dataclasses.dataclass(frozen=True)
class SensorModel:
    """Concrete :class:`Sensor`: a named bundle of a sensor module's pure functions."""

    name: str
    truth_names: tuple[str, ...]
    measurement_shape: tuple[int, ...]
    init: Callable[..., Any]
    step: Callable[..., tuple[Any, Array, Array]]
    noise_size: Callable[[Any], int]
    init_noise_size: Callable[[Any], int]
    uniform_size: Callable[[Any], int]
    default_params: Callable[[], Any]


def simulate(
    model: Sensor,
    state: Any,
    truths: tuple[Array, ...],
    params: Any,
    dt: float,
    noise: Array,
    uniform: Array,
) -> tuple[Any, Array, Array]:
    """Run ``model.step`` over ``T`` steps: ``truths`` are arrays with a leading time axis, ``noise`` (T, n),
    ``uniform`` (T, 1). Uses ``jax.lax.scan`` when any input is a JAX array, else a Python loop.
    Returns ``(final_state, measurements (T, ...), valid (T,))``.
    """
    truths = tuple(truths)
    if namespace(state, truths, params, noise, uniform) is np:
        meas, valid = [], []
        for k in range(np.shape(noise)[0]):
            state, m, v = model.step(state, *(tr[k] for tr in truths), params, dt, noise[k], uniform[k])
            meas.append(m)
            valid.append(v)
        return state, np.stack(meas), np.stack(valid)
    import jax

    def body(s, xs):
        tr, n, u = xs
        s, m, v = model.step(s, *tr, params, dt, n, u)
        return s, (m, v)

    state, (meas, valid) = jax.lax.scan(body, state, (truths, noise, uniform))
    return state, meas, valid

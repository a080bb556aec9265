"""Inputs that vary over an RK4 step: the actuator outputs at the stage times and the integrators that take them.

* ``actuator_stage_outputs`` returns the lag's exact solution at t, t + dt/2 and t + dt: the same values as
  :func:`actuator_step` over dt/2 and dt from the same state (rate-limited ramp included), and a static
  actuator without a rate limit at its input from t = 0+.
* With those inputs an RK4 step of ``x_dot = g(u(t))`` is Simpson's rule on the exact input: 4th order, against
  the analytic integral of a first-order lag's output (error ratio 2^5 per halving for one step, local error).
* The wrong uses are refused with the value named.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from sixdof.dynamics import auv as av
from sixdof.dynamics import marine
from sixdof.dynamics import quadcopter as qd
from sixdof.dynamics.actuators import (
    ActuatorParams,
    actuator_init,
    actuator_stage_outputs,
    actuator_step,
    stage_mean,
)
from sixdof.dynamics.integrators import integrate
from sixdof.envs.registration import ENV_IDS, earlier_integration


def test_stage_outputs_are_the_exact_lag_at_the_stage_times():
    p = ActuatorParams(tau=np.array([0.2, 0.5]), rate_limit=np.array([np.inf, 1.0]), gain=np.array([1.0, 0.5]))
    s = actuator_init(p, np.array([0.0, 0.0]))
    cmd = np.array([1.0, 3.0])  # the second channel slews at 1 unit/s for the whole step
    new, y0, y_mid, y_end = actuator_stage_outputs(s, cmd, p, 0.1)
    np.testing.assert_array_equal(y0, p.gain * s.output)
    np.testing.assert_allclose(y_mid, actuator_step(s, cmd, p, 0.05)[1], rtol=0, atol=0)
    np.testing.assert_allclose(y_end, actuator_step(s, cmd, p, 0.1)[1], rtol=0, atol=0)
    # first channel: 1 - exp(-t / tau); second: the slew-limited ramp R t, times the gain 0.5
    np.testing.assert_allclose(y_mid, [1 - math.exp(-0.05 / 0.2), 0.5 * 0.05], rtol=1e-14)
    np.testing.assert_allclose(y_end, [1 - math.exp(-0.1 / 0.2), 0.5 * 0.1], rtol=1e-14)
    np.testing.assert_array_equal(new.output, actuator_step(s, cmd, p, 0.1)[0].output)


def test_end_sampling_holds_the_end_value_and_static_actuators_jump_at_once():
    p = ActuatorParams(tau=0.3)
    s = actuator_init(p, 0.0)
    _, y, y_mid, y_end = actuator_stage_outputs(s, np.array([2.0]), p, 0.1, sampling="end")
    assert y_mid is None and y_end is None
    np.testing.assert_array_equal(y, actuator_step(s, np.array([2.0]), p, 0.1)[1])
    static = ActuatorParams(tau=1.0, lag=False)  # no lag and no rate limit: the output is the input after t = 0
    _, y0, y_mid, y_end = actuator_stage_outputs(actuator_init(static, 0.0), np.array([2.0]), static, 0.1)
    np.testing.assert_array_equal(np.concatenate([y0, y_mid, y_end]), [2.0, 2.0, 2.0])
    limited = ActuatorParams(tau=1.0, lag=False, rate_limit=5.0)  # a pure rate limiter starts from its output
    _, y0, y_mid, y_end = actuator_stage_outputs(actuator_init(limited, 0.0), np.array([2.0]), limited, 0.1)
    np.testing.assert_allclose(np.concatenate([y0, y_mid, y_end]), [0.0, 0.25, 0.5], rtol=1e-14)


def test_simpson_mean_of_the_stage_outputs():
    f = lambda y: y**2  # noqa: E731
    assert stage_mean(f, 1.0, 2.0, 3.0) == pytest.approx((1.0 + 16.0 + 9.0) / 6.0)
    assert stage_mean(f, 3.0, None, None) == 9.0


def _lag_step_error(h: float) -> float:
    """|RK4 step of x_dot = u(t)^2 with the stage outputs - the exact integral| for u the lag's output."""
    p = ActuatorParams(tau=0.05)
    _, y0, y_mid, y_end = actuator_stage_outputs(actuator_init(p, 0.5), np.array([1.0]), p, h)
    x1 = integrate(lambda x, u: u**2, np.zeros(1), h, y0, args_mid=(y_mid,), args_end=(y_end,))
    return abs(float(x1[0]) - _exact(h))


def _exact(h: float, tau: float = 0.05) -> float:
    """int_0^h u(t)^2 dt for the lag output u(t) = 1 - 0.5 exp(-t / tau) (from 0.5 towards 1)."""
    return h - tau * (1 - math.exp(-h / tau)) + 0.125 * tau * (1 - math.exp(-2 * h / tau))


def test_rk4_with_stage_inputs_is_fourth_order_on_a_lag_output():
    errs = [_lag_step_error(h) for h in (0.02, 0.01, 0.005, 0.0025)]
    ratios = [a / b for a, b in zip(errs, errs[1:])]
    # one step: local error O(h^5), ratio 32 per halving (Simpson's rule on a smooth input)
    assert all(25.0 < r < 40.0 for r in ratios), (errs, ratios)
    # the held end value (the scheme before) is only O(h^2) locally: ratio 4 per halving
    p = ActuatorParams(tau=0.05)
    held = []
    for h in (0.01, 0.005, 0.0025):
        _, y, _, _ = actuator_stage_outputs(actuator_init(p, 0.5), np.array([1.0]), p, h, sampling="end")
        held.append(abs(float(y[0]) ** 2 * h - _exact(h)))
    assert all(3.0 < a / b < 5.0 for a, b in zip(held, held[1:])), held
    assert errs[1] < 1e-3 * held[0]  # at h = 10 ms


def test_varying_inputs_equal_held_ones_when_constant():
    x = qd.make_state(position=(0, 0, 1), velocity=(0.1, 0, 0), euler=(0.1, -0.05, 0.3), omega=(0.2, 0.1, -0.3))
    w = np.array([1500.0, 1550.0, 1450.0, 1520.0])
    p = qd.crazyflie()
    np.testing.assert_allclose(qd.quad_step(x, w, p, 0.01, w_mid=w, w_end=w), qd.quad_step(x, w, p, 0.01),
                               rtol=1e-14, atol=1e-15)
    xa = marine.make_state((0, 0, 5), (0.05, 0.1, 0.3), (1.5, 0.1, 0.05, 0.02, 0.03, 0.04))
    u = np.array([0.1, -0.05, 1200.0])
    pa = av.remus100()
    np.testing.assert_allclose(av.auv_step(xa, u, pa, 0.05, u_mid=u, u_end=u), av.auv_step(xa, u, pa, 0.05),
                               rtol=1e-14, atol=1e-15)


def test_wrong_uses_are_refused_with_the_value():
    p = ActuatorParams(tau=0.3)
    with pytest.raises(ValueError, match="'middle'"):
        actuator_stage_outputs(actuator_init(p, 0.0), np.array([1.0]), p, 0.1, sampling="middle")
    with pytest.raises(ValueError, match="substeps=2"):
        integrate(lambda x, u: u, np.zeros(1), 0.1, 1.0, substeps=2, args_mid=(1.0,), args_end=(1.0,))
    xa = marine.make_state()
    u = np.array([0.0, 0.0, 1000.0])
    with pytest.raises(ValueError, match="u_end=None"):
        av.auv_step(xa, u, av.remus100(), 0.05, u_mid=u)
    with pytest.raises(ValueError, match="u_mid"):
        av.auv_step(xa, u, av.remus100(), 0.05, u_mid=np.zeros(2), u_end=u)
    import gymnasium as gym

    import sixdof  # noqa: F401

    with pytest.raises(ValueError, match="'ends'"):
        gym.make("QuadHover-v0", backend="numpy", actuator_sampling="ends")
    with pytest.raises(ValueError, match="'Nope-v0'"):
        earlier_integration("Nope-v0")
    assert {earlier_integration(i)["substeps"] for i in ENV_IDS} == {2, 5}

"""The ocean current of a marine episode (AUV and ROV tasks).

Gauss-Markov variations of speed and direction about a per-episode mean (Fossen 2021, sec. 8.3;
:mod:`sixdof.dynamics.disturbances.current`), plus the constant current a calibrated vehicle carries
(:func:`sixdof.dynamics.marine_effects.current_offset`). ``params`` is the task's parameter set: it needs
``current`` (:class:`~sixdof.dynamics.disturbances.current.CurrentParams`), ``current_on``, ``vehicle`` and
``dt`` [s]. Velocities are NED [m/s].
"""

from __future__ import annotations

import dataclasses
from typing import Any

from sixdof.dynamics.backend import namespace
from sixdof.dynamics.disturbances.current import (
    CurrentState,
    current_init,
    current_ned,
    current_step,
    current_velocity,
)

__all__ = ["episode_current_reset", "episode_current_step"]

Array = Any


def episode_current_reset(params: Any, speed_mean: Array, direction_mean: Array,
                          noise: Array) -> tuple[CurrentState, Array]:
    """(current state, velocity now) at reset: the episode's mean speed [m/s] and direction beta [rad], the
    initial value drawn from the stationary law of the variations with ``noise`` (3 standard normals)."""
    xp = namespace(noise, speed_mean)
    cp = params.current
    sd_V = cp.speed_sigma / xp.sqrt(2.0 * xp.maximum(cp.speed_mu, 1e-12))
    sd_b = cp.beta_sigma / xp.sqrt(2.0 * xp.maximum(cp.beta_mu, 1e-12))
    c0 = xp.stack([xp.abs(speed_mean + sd_V * noise[0]), 0.0 * noise[1] + cp.alpha_mean,
                   direction_mean + sd_b * noise[2]])
    state = current_init(cp, c0)
    v_c = current_ned(state.x) if params.current_on else xp.zeros(3)
    return state, v_c


def episode_current_step(state: CurrentState, mean: Array, params: Any,
                         noise: Array) -> tuple[CurrentState, Array, Array, Array]:
    """(new state, velocity at the start and at the end of the control step, its rate [m/s^2]): the current
    varies linearly in time over the step; ``mean`` is the episode's [speed, direction]."""
    xp = namespace(noise, mean)
    if params.current_on:
        cp = dataclasses.replace(params.current, speed_mean=mean[0], beta_mean=mean[1])
        state = current_step(state, cp, params.dt, noise)
        v_c1, a_c = current_velocity(state, cp)
    else:
        v_c1, a_c = xp.zeros(3), xp.zeros(3)
    return state, v_c1 - a_c * params.dt, v_c1, a_c

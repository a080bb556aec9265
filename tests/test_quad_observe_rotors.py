"""``observe_rotors=True`` appends the rotor speeds to the quadcopter observation and changes nothing else."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import sixdof  # noqa: F401


@pytest.mark.parametrize("env_id", ["QuadHover-v0", "QuadTrack-v0"])
def test_rotor_observation_is_the_motor_state_and_the_rest_is_unchanged(env_id):
    plain = gym.make(env_id, backend="numpy")
    rot = gym.make(env_id, backend="numpy", observe_rotors=True)
    assert plain.observation_space.shape == (25,) and rot.observation_space.shape == (29,)
    o1, i1 = plain.reset(seed=4)
    o2, i2 = rot.reset(seed=4)
    w_max = float(rot.unwrapped.params.vehicle.w_max)
    rng = np.random.default_rng(0)
    for _ in range(30):
        np.testing.assert_array_equal(o1, o2[:25])
        w = np.asarray(i2["state"])[13:17]  # true rotor speeds [rad/s]
        np.testing.assert_allclose(o2[25:], 2 * (w / w_max) ** 2 - 1, rtol=1e-5, atol=1e-6)
        a = rng.uniform(-0.3, 0.1, 4).astype(np.float32)
        o1, r1, *_, i1 = plain.step(a)
        o2, r2, *_, i2 = rot.step(a)
        assert r1 == r2
    # the lagged rotors trail a step change of the command (first-order lag, tau 25 ms > dt 10 ms)
    before = o2[25:].copy()
    o2, *_ = rot.step(np.ones(4, np.float32))
    assert np.all(o2[25:] > before) and np.all(o2[25:] < 1.0)

"""The vector env split over two CPU devices equals the unsharded env (steps, autoreset, on-device rollout).

JAX fixes its CPU device count when it starts, so the sharded cases run in a fresh interpreter that calls
``use_cpu_devices(2)`` first; the error cases need no second device.
"""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap

import pytest

jax = pytest.importorskip("jax")
# Sharding lives in the shell (envs/sharding.py, SixDofVectorEnv), not in the tasks, so one task covers it; the
# marine ROV case doubled this test's compile time (131 s of a cold 17-minute suite) for the same code path.
IDS = ("QuadHover-v0",)

SCRIPT = textwrap.dedent('''
    import json, sys
    import numpy as np
    from sixdof.envs.sharding import use_cpu_devices
    use_cpu_devices(2)
    import jax
    jax.config.update("jax_enable_x64", True)
    import jax.numpy as jnp
    import gymnasium as gym
    import sixdof  # noqa: F401
    from sixdof.envs.shell import make_rollout
    out = {"devices": len(jax.devices())}
    n, steps = 8, 60
    for env_id in sys.argv[1:]:
        runs = {}
        for shards in (1, 2):
            v = gym.make_vec(env_id, n, vectorization_mode="vector_entry_point", num_shards=shards,
                             max_episode_steps=25)
            obs, _ = v.reset(seed=3)
            rng = np.random.default_rng(0)
            rows, dones = [obs], 0
            for _ in range(steps):
                obs, r, te, tr, info = v.step(rng.uniform(-1, 1, (n, v.single_action_space.shape[0])))
                rows += [obs, r[:, None], info["state"]]
                dones += int(np.sum(te | tr))
            w = jnp.asarray(np.random.default_rng(1).normal(0, 1, (obs.shape[1], v.single_action_space.shape[0])))
            fn = make_rollout(v.unwrapped, lambda p, o, k: jnp.tanh(o @ p), 20)
            carry, batch = fn(v.unwrapped.carry, w, jax.random.PRNGKey(0))
            rows += [np.asarray(batch.obs).reshape(-1, obs.shape[1]), np.asarray(batch.rewards).reshape(-1, 1)]
            runs[shards] = (rows, dones, v.unwrapped.num_shards, str(v.unwrapped._state.task.x.sharding))
        (a, da, s1, _), (b, db, s2, sh) = runs[1], runs[2]
        dev = max(float(np.max(np.abs(np.asarray(x, float) - np.asarray(y, float)))) for x, y in zip(a, b))
        out[env_id] = {"max_abs_diff": dev, "dones": da, "dones_sharded": db, "shards": [s1, s2], "sharding": sh}
    print(json.dumps(out))
''')


def test_two_shards_equal_one():
    proc = subprocess.run([sys.executable, "-c", SCRIPT, *IDS], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    res = json.loads(proc.stdout.strip().splitlines()[-1])
    assert res["devices"] == 2
    for env_id in IDS:
        r = res[env_id]
        assert r["shards"] == [1, 2] and "'env'" in r["sharding"], r
        assert r["dones"] > 8 and r["dones"] == r["dones_sharded"]  # autoreset happened, in both alike
        assert r["max_abs_diff"] < 1e-9, r


def test_shard_count_errors_name_the_values():
    import gymnasium as gym

    import sixdof  # noqa: F401
    from sixdof.envs.sharding import resolve_shards, use_cpu_devices

    have = len(jax.local_devices())
    with pytest.raises(ValueError, match=f"num_shards={have + 1} but JAX has {have}"):
        gym.make_vec("QuadHover-v0", 4 * (have + 1), vectorization_mode="vector_entry_point", num_shards=have + 1)
    with pytest.raises(ValueError, match="num_shards must be an int >= 1, got 0"):
        resolve_shards(4, 0)
    assert resolve_shards(4 * have, None) == 1  # opt-in: the default is one shard
    with pytest.raises(ValueError, match="got -1"):
        use_cpu_devices(-1)
    jax.numpy.zeros(1).block_until_ready()  # the backend runs now
    if len(jax.devices("cpu")) == 1:
        with pytest.raises(RuntimeError, match="already started with 1 CPU device"):
            use_cpu_devices(2)

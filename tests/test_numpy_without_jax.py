"""The numpy backend without JAX: a numpy-only process never imports JAX, a process where JAX is blocked (not
installed) runs every env on numpy, and parameter dataclasses made before JAX's import still become pytrees.

Each case runs in a fresh interpreter (this test process has JAX imported already)."""

from __future__ import annotations

import json
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest

import sixdof  # noqa: F401  (registers the ids)

IDS = [e for e in gym.registry if e.startswith(("Quad", "AUV", "ROV")) and e.endswith("-v0")]
STEPS = 30

_ROLLOUTS = """
def rollouts(ids, steps):
    \"\"\"{env id: rows of [obs..., reward]} of seeded numpy rollouts (reset(seed=3), uniform actions).\"\"\"
    import gymnasium as gym
    import numpy as np

    out = {}
    for env_id in ids:
        env = gym.make(env_id, backend="numpy")
        obs, _ = env.reset(seed=3)
        rows = [obs.tolist() + [0.0]]
        rng = np.random.default_rng(0)
        for _ in range(steps):
            obs, reward, terminated, truncated, _ = env.step(rng.uniform(-1, 1, env.action_space.shape).astype(np.float32))
            rows.append(obs.tolist() + [float(reward)])
            if terminated or truncated:
                obs, _ = env.reset()
        out[env_id] = rows
    return out
"""  # run in a fresh interpreter and here, the same source


def _run(prelude: str) -> dict:
    code = "\n".join([
        "import json, sys", prelude, "import gymnasium as gym", "import sixdof", _ROLLOUTS,
        f"out = rollouts({IDS!r}, {STEPS})",
        "imported = sys.modules.get('jax') is not None",  # before the default-backend env below (it may import JAX)
        f"print(json.dumps({{'rows': out, 'jax_imported': imported, 'default': gym.make({IDS[0]!r}).unwrapped.backend}}))",
    ])
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    return json.loads(done.stdout.strip().splitlines()[-1])


def _in_process() -> dict:
    """The same rollouts here, where JAX is imported: the numpy backend must not depend on that."""
    scope: dict = {}
    exec(_ROLLOUTS, scope)
    return scope["rollouts"](IDS, STEPS)


def test_there_are_ids_to_check():
    assert len(IDS) >= 7, IDS


@pytest.mark.parametrize("blocked", [False, True], ids=["jax-installed", "jax-blocked"])
def test_numpy_backend_runs_without_importing_jax(blocked):
    # blocked: sys.modules["jax"] = None makes every import of JAX fail, as on a machine without it
    got = _run('sys.modules["jax"] = None' if blocked else "")
    assert got["jax_imported"] is False
    assert got["default"] == "numpy" if blocked else got["default"] == "jax"
    here = _in_process()
    for env_id in IDS:
        np.testing.assert_array_equal(np.array(got["rows"][env_id]), np.array(here[env_id]), err_msg=env_id)


def test_jax_backend_asked_for_without_jax_says_so():
    code = ('import sys; sys.modules["jax"] = None\nimport gymnasium as gym, sixdof\n'
            'try:\n    gym.make("QuadHover-v0", backend="jax")\nexcept ImportError as e:\n    print("ImportError:", e)\n')
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
    assert "ImportError:" in done.stdout and "jax" in done.stdout.lower()


def test_params_made_before_jax_import_are_pytrees():
    # the dataclasses register as pytrees when JAX is imported later, by anyone (here: the user's own import)
    code = """
import dataclasses, json, sys
from sixdof.dynamics import quadcopter as q
from sixdof.dynamics.params import static_field
p = q.crazyflie()
assert "jax" not in sys.modules
import jax, jax.numpy as jnp
leaves = jax.tree_util.tree_leaves(p)
static = [f.name for f in dataclasses.fields(p) if f.metadata.get("sixdof_static")]
doubled = jax.jit(lambda t: jax.tree_util.tree_map(lambda x: 2 * x, t))(p)
print(json.dumps({"leaves": len(leaves), "fields": len(dataclasses.fields(p)), "static": len(static),
                  "type": type(doubled).__name__, "mass": [float(p.mass), float(doubled.mass)]}))
"""
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-3000:]
    got = json.loads(done.stdout.strip().splitlines()[-1])
    assert got["type"] == "QuadParams"
    import jax

    from sixdof.dynamics import quadcopter as q

    # as many leaves as where the class was registered with JAX already imported (this process)
    assert got["leaves"] == len(jax.tree_util.tree_leaves(q.crazyflie())) > 1
    assert got["mass"][1] == pytest.approx(2 * got["mass"][0])

"""Pinned env trajectories: the refactored envs reproduce the trajectories saved from main 90fd971.

``tests/data/reference_trajectories.npz`` was written by ``python tests/test_reference_trajectories.py --write``
on main 90fd971 (before the one-model refactor and the speed work), float64, numpy and JAX backends. Each
rollout flies the env's tuned PID with seeded action perturbations for 1000 steps (new episodes reset with
seed + episode number) and records the privileged state ``info["state"]``, the observation and the reward;
every 5th step is stored. The test replays the same rollouts and requires agreement to 1e-9 (relative to
the signal's scale). The envs have since changed their default integration scheme (actuator output at the
RK4 stage times, fewer substeps); the replay selects 90fd971's scheme through the env options
(``sixdof.envs.registration.earlier_integration``), and the JAX cases draw 90fd971's noise stream
(``noise_stream="split"``; the default is now the counter stream, :mod:`sixdof.envs.noise`), so every other
part of the envs is still pinned.

Bit-level agreement holds only for the same numerical libraries: the rollouts cast actions and observations
to float32, so a one-ulp difference of a numpy/JAX release (seen: numpy 2.4.6 against the release the file
was first written with) or of the CPU's SIMD level (numpy's AVX2 and AVX-512 float64 sin/cos/exp differ in the
last bit: seen as 3.6e-8 on an AVX2 machine against a file written on another) can flip a float32 rounding and
shows as ~1e-8 after 1000 closed-loop steps. The file records the versions and SIMD level it was written with
(``meta|versions``; regenerated from 90fd971's code under the versions CI installs); with others the tolerance
is 1e-6.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np
import pytest

os.environ.setdefault("JAX_ENABLE_X64", "1")

DATA = Path(__file__).resolve().parent / "data" / "reference_trajectories.npz"
STEPS = 1000
EVERY = 5
CASES = [  # (env id, backend, seed)
    ("QuadHover-v0", "numpy", 0),
    ("QuadWaypoint-v0", "numpy", 1),
    ("QuadTrack-v0", "numpy", 2),
    ("AUVDepth-v0", "numpy", 3),
    ("AUVHeading-v0", "numpy", 4),
    ("AUVWaypoint-v0", "numpy", 5),
    ("ROVStationKeep-v0", "numpy", 6),
    ("QuadHover-v0", "jax", 7),
    ("ROVStationKeep-v0", "jax", 8),
    ("AUVDepth-v0", "jax", 9),
]


def rollout(env_id: str, backend: str, seed: int, steps: int = STEPS) -> dict[str, np.ndarray]:
    import gymnasium as gym

    import sixdof  # noqa: F401
    from sixdof.baselines import make_pid

    from sixdof.envs.registration import earlier_integration

    # 90fd971's integration (the actuator's end-of-substep output held over each substep, its substep counts),
    # now an env option; the defaults since feed the lags' outputs to the RK4 stages at their times. The JAX
    # backend draws 90fd971's noise with noise_stream="split" (the default since is the counter stream).
    extra = {"noise_stream": "split"} if backend in ("jax", "native") else {}
    env = gym.make(env_id, backend=backend, disable_env_checker=True, **earlier_integration(env_id), **extra)
    agent = make_pid(env)
    rng = np.random.default_rng(seed)
    episode = 0
    obs, info = env.reset(seed=seed)
    agent.reset()
    states, observations, rewards = [], [], []
    for k in range(steps):
        a = np.clip(np.asarray(agent.act(obs), dtype=np.float64) + 0.1 * rng.uniform(-1, 1, env.action_space.shape),
                    -1.0, 1.0).astype(np.float32)
        obs, r, term, trunc, info = env.step(a)
        if k % EVERY == 0:
            states.append(np.asarray(info["state"], dtype=np.float64))
            observations.append(np.asarray(obs, dtype=np.float64))
        rewards.append(float(r))
        if term or trunc:
            episode += 1
            obs, info = env.reset(seed=seed + 1000 * episode)
            agent.reset()
    env.close()
    return {"state": np.stack(states), "obs": np.stack(observations), "reward": np.asarray(rewards)}


def versions() -> str:
    """The numerical library versions a bit-level comparison depends on."""
    import platform

    import scipy

    try:
        import jax

        jv = jax.__version__
    except ImportError:  # pragma: no cover - jax is a dependency
        jv = "none"
    # numpy dispatches float64 sin/cos/exp to different SIMD kernels (AVX2 vs AVX-512) whose last bits differ,
    # so the CPU's highest dispatched instruction-set level is part of what the bits depend on
    try:
        feats = np._core._multiarray_umath.__cpu_features__  # type: ignore[attr-defined]
        simd = max((k for k, v in feats.items() if v and k.startswith("X86_V")), default="none")
    except AttributeError:  # pragma: no cover - other numpy layouts / CPUs
        simd = "unknown"
    return (f"numpy {np.__version__}; jax {jv}; scipy {scipy.__version__}; python {platform.python_version()}; "
            f"simd {simd}")


def _key(env_id: str, backend: str) -> str:
    return f"{env_id}|{backend}"


@pytest.mark.parametrize("env_id,backend,seed", CASES, ids=[_key(c[0], c[1]) for c in CASES])
def test_trajectory_matches_reference(env_id: str, backend: str, seed: int) -> None:
    if backend == "jax":
        pytest.importorskip("jax")
    ref = np.load(DATA)
    tol = 1e-9 if "meta|versions" in ref.files and str(ref["meta|versions"]) == versions() else 1e-6
    got = rollout(env_id, backend, seed)
    for name in ("state", "obs", "reward"):
        want = ref[f"{_key(env_id, backend)}|{name}"]
        assert got[name].shape == want.shape, name
        scale = np.maximum(np.max(np.abs(want), axis=0), 1e-3)
        err = np.max(np.abs(got[name] - want) / scale)
        assert err < tol, f"{env_id} ({backend}) {name}: max relative deviation {err:.3g} (tolerance {tol:g})"



@pytest.mark.parametrize("env_id,seed", [(c[0], c[2]) for c in CASES if c[1] == "jax"], ids=lambda v: str(v))
def test_native_backend_reproduces_the_jax_reference(env_id: str, seed: int) -> None:
    """backend="native" runs the JAX step compiled to C: its 1000-step float64 rollouts follow the pinned JAX
    trajectories. Its sin/exp/... are the C library's, not XLA's (last-bit differences), so the tolerance is
    the one for other numerical libraries, 1e-6."""
    pytest.importorskip("jax")
    ref = np.load(DATA)
    got = rollout(env_id, "native", seed)
    for name in ("state", "obs", "reward"):
        want = ref[f"{_key(env_id, 'jax')}|{name}"]
        scale = np.maximum(np.max(np.abs(want), axis=0), 1e-3)
        err = np.max(np.abs(got[name] - want) / scale)
        assert err < 1e-6, f"{env_id} (native) {name}: max relative deviation {err:.3g}"


if __name__ == "__main__":  # regenerate (only on purpose: the file pins the physics)
    if "--write" not in sys.argv:
        raise SystemExit("usage: python tests/test_reference_trajectories.py --write")
    import jax

    jax.config.update("jax_enable_x64", True)
    out = {}
    for env_id, backend, seed in CASES:
        ro = rollout(env_id, backend, seed)
        for name, v in ro.items():
            out[f"{_key(env_id, backend)}|{name}"] = v
        print(env_id, backend, {k: v.shape for k, v in ro.items()}, flush=True)
    out["meta|versions"] = np.array(versions())
    DATA.parent.mkdir(exist_ok=True)
    np.savez_compressed(DATA, **out)
    print("wrote", DATA)

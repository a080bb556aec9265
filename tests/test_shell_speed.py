"""Shell-level speed and API features: on-device rollouts, masked autoreset, compile cache, API errors and flags."""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest

import sixdof  # noqa: F401  (registers the ids)
from sixdof.dynamics.params import params_dataclass
from sixdof.envs.registration import ENV_IDS
from sixdof.envs.shell import get_param, randomize_params, set_param
from sixdof.envs.vector_shell import make_rollout

jax = pytest.importorskip("jax")
jnp = jax.numpy

ENV_ID = "QuadHover-v0"


def _policy(w, obs, key):
    """A deterministic linear policy of the observation (key unused), in [-1, 1] after the env's clip."""
    del key
    return jnp.tanh(obs @ w)


def _weights(venv, seed=0):
    rng = np.random.default_rng(seed)
    n_obs, n_act = venv.single_observation_space.shape[0], venv.single_action_space.shape[0]
    return jnp.asarray(rng.normal(0.0, 2.0, size=(n_obs, n_act)))


@pytest.mark.parametrize("mode", ["next", "same"])
def test_rollout_equals_repeated_step_calls_with_autoreset(mode):
    """K steps in one lax.scan == K calls of step() (obs, actions, rewards, flags), resets included."""
    am = gym.vector.AutoresetMode.NEXT_STEP if mode == "next" else gym.vector.AutoresetMode.SAME_STEP
    n, k = 12, 30
    kw = dict(num_envs=n, max_episode_steps=9, autoreset_mode=am)
    a_env, b_env = gym.make_vec(ENV_ID, **kw), gym.make_vec(ENV_ID, **kw)
    w = _weights(a_env)
    obs_b, _ = b_env.reset(seed=5)
    a_env.reset(seed=5)
    if mode == "next":  # the method, which advances the env
        batch = a_env.unwrapped.rollout(_policy, k, policy_params=w)
    else:  # the functional form on an explicit carry
        carry, batch = make_rollout(a_env.unwrapped, _policy, k)(a_env.unwrapped.carry, w, jax.random.PRNGKey(0))
        a_env.unwrapped.carry = carry
    ends = 0
    for t in range(k):
        np.testing.assert_allclose(np.asarray(batch.obs[t]), obs_b, rtol=1e-6, atol=1e-6)
        act = np.asarray(_policy(w, jnp.asarray(obs_b), None))
        np.testing.assert_allclose(np.asarray(batch.actions[t]), np.clip(act, -1, 1), rtol=1e-6, atol=1e-7)
        obs_b, rew, term, trunc, info = b_env.step(act)
        np.testing.assert_allclose(np.asarray(batch.rewards[t]), rew, rtol=1e-6, atol=1e-6)
        np.testing.assert_array_equal(np.asarray(batch.terminated[t]), term)
        np.testing.assert_array_equal(np.asarray(batch.truncated[t]), trunc)
        np.testing.assert_array_equal(np.asarray(batch.info["crashed"][t]), info["crashed"])
        if mode == "same":
            np.testing.assert_allclose(np.asarray(batch.info["final_obs"][t]), info["final_obs"], rtol=1e-6, atol=1e-6)
        ends += int(np.sum(term | trunc))
    assert ends >= n  # every sub-env ended at least once (limit 9 < 30): autoreset ran inside the scan
    np.testing.assert_allclose(np.asarray(batch.next_obs), obs_b, rtol=1e-6, atol=1e-6)
    # the env advanced: the next step() continues from the rollout's end
    act = np.zeros((n, a_env.single_action_space.shape[0]), np.float32)
    np.testing.assert_allclose(a_env.step(act)[0], b_env.step(act)[0], rtol=1e-6, atol=1e-6)


def test_masked_reset_equals_full_reset_for_any_count():
    """The gather/scatter reset of the sub-envs that ended equals the full vmapped reset on those sub-envs."""
    n = 12  # as in the rollout test above (its reset compile is reused)
    venv = gym.make_vec(ENV_ID, num_envs=n).unwrapped
    assert venv.reset_capacity(n) < n  # so all three branches (none, some, all) are exercised
    venv.reset(seed=3)
    keys, state, params = venv._keys, venv._state, venv._params_dev
    other_keys = jax.vmap(lambda k: jax.random.fold_in(k, 7))(keys)
    fresh_keys, fresh = jax.vmap(venv._reset_one, in_axes=(0, None))(other_keys, params)
    fn = jax.jit(venv._reset_where)
    rng = np.random.default_rng(1)
    for count in (0, 3, venv.reset_capacity(n), 10, n):
        mask = np.zeros(n, bool)
        mask[rng.choice(n, count, replace=False)] = True
        k_out, s_out = fn(jnp.asarray(mask), other_keys, keys, state, params)
        sel = lambda a, b: np.where(mask.reshape((n,) + (1,) * (np.ndim(a) - 1)), a, b)
        for got, want in zip(jax.tree_util.tree_leaves((k_out, s_out)),
                             jax.tree_util.tree_leaves(jax.tree_util.tree_map(sel, (fresh_keys, fresh), (keys, state)))):
            # equal up to the last bit of float64 (a batch of m vs N resets may fuse differently)
            np.testing.assert_allclose(np.asarray(got), np.asarray(want), rtol=1e-12, atol=1e-15)


def test_unknown_reset_option_raises_naming_it():
    env = gym.make(ENV_ID)
    with pytest.raises(ValueError, match=r"unknown reset option.*'prams'.*allowed.*'params'"):
        env.reset(seed=0, options={"prams": None})
    env.reset(seed=0, options={"params": env.unwrapped.params})  # the known one still works
    venv = gym.make_vec(ENV_ID, num_envs=3)
    with pytest.raises(ValueError, match=r"unknown reset option.*'foo'"):
        venv.reset(seed=0, options={"foo": 1})


def test_flags_are_numpy_bools_in_single_and_vector_info():
    env = gym.make(ENV_ID)
    _, info0 = env.reset(seed=0)
    assert isinstance(info0["diverged"], np.bool_)
    _, _, _, _, info = env.step(np.zeros(env.action_space.shape, np.float32))
    for k in ("crashed", "out_of_bounds", "flipped", "success", "in_tolerance", "diverged"):
        assert isinstance(info[k], np.bool_), (k, type(info[k]))
    assert isinstance(info["position_error"], float)
    venv = gym.make_vec(ENV_ID, num_envs=3)
    venv.reset(seed=0)
    _, _, _, _, vinfo = venv.step(np.zeros(venv.action_space.shape, np.float32))
    for k in ("crashed", "out_of_bounds", "flipped", "success", "in_tolerance", "diverged"):
        assert vinfo[k].dtype == np.bool_ and vinfo[k].shape == (3,), k
    assert vinfo["position_error"].dtype == np.float64


def test_vector_non_finite_action_error_names_the_sub_envs():
    venv = gym.make_vec(ENV_ID, num_envs=3)
    venv.reset(seed=0)
    a = np.zeros(venv.action_space.shape, np.float32)
    a[0, 0], a[2, 2] = np.nan, np.inf
    with pytest.raises(ValueError, match=r"sub-envs \[0, 2\]"):
        venv.step(a)


def test_human_render_on_headless_machine_raises_clearly(monkeypatch):
    import matplotlib

    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr(matplotlib, "get_backend", lambda: "agg")
    with pytest.raises(RuntimeError, match="render_mode='human'.*rgb_array"):
        gym.make(ENV_ID, render_mode="human")


@params_dataclass
class _Veh:
    mass: float = 1.0
    effects: dict = dataclasses.field(default_factory=dict)


@params_dataclass
class _Task:
    vehicle: _Veh = dataclasses.field(default_factory=_Veh)


def test_dotted_paths_reach_into_effect_mappings():
    p = _Task(vehicle=_Veh(effects={"thrust_factor": np.array([1.0, 1.0, 1.0, 1.0])}))
    np.testing.assert_array_equal(get_param(p, "vehicle.effects.thrust_factor"), np.ones(4))
    assert get_param(p, "vehicle.effects.thrust_factor[2]") == 1.0
    q = set_param(p, "vehicle.effects.thrust_factor[2]", 0.8)
    assert get_param(q, "vehicle.effects.thrust_factor").tolist() == [1.0, 1.0, 0.8, 1.0]
    assert get_param(p, "vehicle.effects.thrust_factor")[2] == 1.0  # the original is untouched
    with pytest.raises(ValueError, match="thrust_fctor"):
        get_param(p, "vehicle.effects.thrust_fctor")
    with pytest.raises(ValueError, match="vehicle.mas"):
        set_param(p, "vehicle.mas", 2.0)
    # randomize scales each element by its own U(1 - r, 1 + r) factor, also inside jit
    u = np.array([0.0, 0.25, 0.75, 1.0])
    r = randomize_params(p, {"vehicle.effects.thrust_factor": 0.1}, u)
    np.testing.assert_allclose(get_param(r, "vehicle.effects.thrust_factor"), 1.0 + 0.1 * (2 * u - 1))
    rj = jax.jit(lambda uu: randomize_params(p, {"vehicle.effects.thrust_factor[1]": 0.1}, uu))(jnp.array([1.0]))
    np.testing.assert_allclose(np.asarray(get_param(rj, "vehicle.effects.thrust_factor")), [1.0, 1.1, 1.0, 1.0])


def test_randomize_path_errors_name_the_path():
    with pytest.raises(ValueError, match="vehicle.masss"):
        gym.make(ENV_ID, randomize={"vehicle.masss": 0.1})
    with pytest.raises(ValueError, match="vehicle.effects.no_such_effect"):
        gym.make_vec(ENV_ID, num_envs=2, randomize={"vehicle.effects.no_such_effect": 0.1})


def test_compile_cache_dir_from_env_var_and_off(tmp_path):
    """A fresh process (no user JAX cache setting) writes compiled shells to $SIXDOF_JAX_CACHE; 'off' disables."""
    code = ("import gymnasium as gym, jax, sixdof\n"
            "env = gym.make('QuadHover-v0')\n"  # constructing a JAX shell turns the cache on
            "print('DIR', jax.config.jax_compilation_cache_dir, jax.config.jax_persistent_cache_min_compile_time_secs)\n"
            "jax.config.update('jax_persistent_cache_min_compile_time_secs', 0.0)\n"  # cache even a tiny compile
            "print(jax.jit(lambda x: x * 2.0 + 1.0)(jax.numpy.ones(3)))\n")
    base = {k: v for k, v in os.environ.items() if k not in ("JAX_COMPILATION_CACHE_DIR", "SIXDOF_JAX_CACHE")}
    cache = tmp_path / "cache"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300,
                         env={**base, "SIXDOF_JAX_CACHE": str(cache), "JAX_PLATFORMS": "cpu"})
    assert out.returncode == 0, out.stderr
    assert f"DIR {cache} 0.5" in out.stdout
    assert cache.is_dir() and any(cache.iterdir())  # JAX wrote the compiled function there
    off = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300,
                         env={**base, "SIXDOF_JAX_CACHE": "off", "JAX_PLATFORMS": "cpu"})
    assert off.returncode == 0, off.stderr
    assert "DIR None 1.0" in off.stdout


def test_user_cache_setting_is_left_alone():
    before = jax.config.jax_compilation_cache_dir  # set by tests/conftest.py, like a user would
    assert before
    gym.make(ENV_ID).reset(seed=0)
    assert jax.config.jax_compilation_cache_dir == before


def _avals(tree):
    return [(jax.tree_util.keystr(p), str(jax.typeof(x)))
            for p, x in jax.tree_util.tree_flatten_with_path(tree)[0]]


@pytest.mark.parametrize("env_id", sorted(ENV_IDS))
def test_vector_step_state_has_the_reset_types(env_id):
    """The state a step returns has exactly the avals (dtype, shape, weak type) of the reset state, so the jitted
    step is traced and compiled once, not again on the second call (a weak-typed int in the waypoint tasks'
    reset made every make_vec user pay a second compile: 21k instead of 620k steps/s over 50 steps)."""
    venv = gym.make_vec(env_id, 3, vectorization_mode="vector_entry_point")
    venv.reset(seed=0)
    ve = venv.unwrapped
    acts = np.zeros((3, venv.single_action_space.shape[0]), np.float32)
    # the device step on the reset's own pytree (what an unpacked carry, N > PACK_STATE_MAX_ENVS, passes)
    keys, state = ve._reset_fn(ve._keys, ve._params_dev)
    out = jax.eval_shape(ve._device_step, keys, state, ve._needs_reset, jnp.asarray(acts), ve._params_dev,
                         ve._limit_operand(), ve._step_constants(ve._params_dev))
    assert _avals(tuple(out[:3])) == _avals((keys, state, ve._needs_reset))
    # and the packed carry the env's own step passes
    before = _avals((ve._keys, ve._packed_state, ve._needs_reset))
    venv.step(acts)
    assert _avals((ve._keys, ve._packed_state, ve._needs_reset)) == before
    venv.close()


def test_episode_limit_is_an_operand_not_a_recompile():
    """Vector envs that differ only in max_episode_steps share one jitted step (and its compile); each still
    truncates at its own limit."""
    envs = {lim: gym.make_vec(ENV_ID, num_envs=3, max_episode_steps=lim) for lim in (4, 7)}
    zero = np.zeros((3, envs[4].single_action_space.shape[0]), np.float32)
    for lim, venv in envs.items():
        venv.reset(seed=2)
        assert venv.unwrapped._packed_step() is envs[4].unwrapped._packed_step()
        ends = [bool(np.any(venv.step(zero)[3])) for _ in range(lim)]
        assert ends == [False] * (lim - 1) + [True], (lim, ends)
        venv.close()


def test_batched_seed_keys_equal_one_key_per_seed():
    """The vector env's reset builds its per-sub-env keys in one vmapped call: the same keys as PRNGKey(seed + i)."""
    from sixdof.envs.shell import _seed_keys

    for seeds in ([0, 1, 7, 2**31 - 1], [2**31 + 3, 5], list(range(100, 140))):
        want = np.stack([np.asarray(jax.random.PRNGKey(s)) for s in seeds])
        np.testing.assert_array_equal(np.asarray(_seed_keys(seeds)), want)


def test_tree_packer_round_trip_is_exact_for_every_dtype():
    """Packing keeps each dtype in its own array: ints past float32's 2^24, bools and float64 come back exactly."""
    from sixdof.envs.packing import TreePacker

    n = 5
    tree = {"t": jnp.arange(n, dtype=jnp.int32) + 2**24 + 1, "flag": jnp.arange(n) % 2 == 0,
            "x": (jnp.linspace(0.0, 1.0, n * 6).reshape(n, 2, 3), jnp.ones((n,), jnp.float32) / 3)}
    packer = TreePacker(tree, batch_ndim=1)
    packed = jax.jit(packer.pack)(tree)
    assert len(packed) == len(set(str(x.dtype) for x in jax.tree_util.tree_leaves(tree)))
    assert all(p.shape[0] == n for p in packed)
    back = jax.jit(packer.unpack)(packed)
    for a, b in zip(jax.tree_util.tree_leaves(back), jax.tree_util.tree_leaves(tree)):
        assert a.dtype == b.dtype and a.shape == b.shape
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert TreePacker(tree, 1) == packer and hash(TreePacker(tree, 1)) == hash(packer)
    assert TreePacker(tree, 1, enabled=False) != packer
    assert TreePacker(tree, 1, enabled=False).pack(tree) is tree
    unbatched = TreePacker({"a": jnp.zeros(()), "b": jnp.ones((3, 3))}, batch_ndim=0)
    assert [p.shape for p in unbatched.pack({"a": jnp.zeros(()), "b": jnp.ones((3, 3))})] == [(10,)]
    with pytest.raises(ValueError, match="expected 1 packed arrays"):
        unbatched.unpack(())


def test_packed_and_unpacked_vector_carry_step_alike():
    """The packed carry (small N) and the plain pytree carry (large N) are the same env: equal trajectories."""
    n, steps = 3, 25
    runs = []
    for pack_max in (512, 0):
        venv = gym.make_vec(ENV_ID, num_envs=n, max_episode_steps=10)
        venv.unwrapped.PACK_STATE_MAX_ENVS = pack_max
        obs, _ = venv.reset(seed=4)
        assert venv.unwrapped._state_packer.enabled == (pack_max > 0)
        rng = np.random.default_rng(0)
        rows = [obs]
        for _ in range(steps):
            obs, r, te, tr, info = venv.step(rng.uniform(-1, 1, (n, 4)).astype(np.float32))
            rows += [obs, r, te, tr, info["state"]]
        rows.append(np.asarray(venv.unwrapped.state.task.x))
        runs.append(rows)
        venv.close()
    for a, b in zip(*runs):
        np.testing.assert_array_equal(a, b)


def test_vector_carry_holds_params_only_when_randomised():
    """Without randomisation the carry holds no per-sub-env parameter copy (the nominal ones apply); the public
    ``state`` still shows them broadcast, and sub-env i still equals the single env reset with seed + i."""
    n = 3
    venv = gym.make_vec(ENV_ID, num_envs=n)
    obs, _ = venv.reset(seed=5)
    u = venv.unwrapped
    assert u._state.params is None and u.carry.state.params is None
    mass = np.asarray(u.state.params.vehicle.mass)
    assert mass.shape == (n,) and np.all(mass == float(u.params.vehicle.mass))
    act = np.random.default_rng(0).uniform(-1, 1, (6, n, 4)).astype(np.float32)
    rows = [venv.step(a)[0] for a in act]
    env = gym.make(ENV_ID)
    o1, _ = env.reset(seed=5 + 1)
    np.testing.assert_allclose(obs[1], o1, rtol=1e-5, atol=1e-6)
    for a, row in zip(act, rows):
        np.testing.assert_allclose(row[1], env.step(a[1])[0], rtol=1e-5, atol=1e-5)
    rnd = gym.make_vec(ENV_ID, num_envs=n, randomize={"vehicle.mass": 0.2})
    rnd.reset(seed=5)
    assert np.asarray(rnd.unwrapped._state.params.vehicle.mass).shape == (n,)
    venv.close(), rnd.close(), env.close()


@pytest.mark.parametrize("env_id", ["ROVStationKeep-v0", "AUVDepth-v0"])
def test_vector_carry_rebuilds_parameter_derived_constants(env_id):
    """Without randomisation the marine carry holds no per-sub-env copy of the episode constants (M, M^-1, ...;
    the task's ``constants_field``): the step is passed them, computed once per parameter set, so its compiled
    graph has no LAPACK call (M^-1 is not inverted again in every step), and new parameters set through the
    carry bring their own constants. The public ``state`` shows them, equal to the single env's; sub-env i still
    equals the single env at seed + i. With randomisation the constants stay per sub-env and follow each
    sub-env's parameters."""
    n = 3
    venv = gym.make_vec(env_id, num_envs=n)
    obs, _ = venv.reset(seed=2)
    u = venv.unwrapped
    assert u.task.constants_field == "consts" and u._state.task.consts is None
    env = gym.make(env_id)
    o1, _ = env.reset(seed=2 + 1)
    single = env.unwrapped.state.task.consts
    for name, a, b in zip(single._fields, u.state.task.consts, single):
        if b is None:  # an effect the vehicle does not have (e.g. the AUV's fin_lift)
            assert a is None, name
            continue
        assert np.shape(a) == (n,) + np.shape(b), name
        np.testing.assert_array_equal(np.asarray(a)[1], np.asarray(b), err_msg=name)
    shape = venv.single_action_space.shape
    act = np.random.default_rng(1).uniform(-1, 1, (8, n) + shape).astype(np.float32)
    np.testing.assert_allclose(obs[1], o1, rtol=1e-5, atol=1e-6)
    for a in act:
        np.testing.assert_allclose(venv.step(a)[0][1], env.step(a[1])[0], rtol=1e-5, atol=1e-5)
    assert u._state.task.consts is None
    from sixdof.benchmarks.graph_size import hlo_stats

    args = (u._keys, u._packed_state, u._needs_reset, jnp.asarray(act[0]), u._params_packed, u._limit_dev)
    assert hlo_stats(u._packed_step().lower(*args).compile().as_text())["lapack_calls"] == 0
    heavy = gym.make_vec(env_id, num_envs=n, params=set_param(u.params, "vehicle.mass", 1.5 * u.params.vehicle.mass))
    heavy.reset(seed=4)
    u.carry = heavy.unwrapped.carry  # keys, state, flags and the heavier vehicle's parameters
    for a in act:
        np.testing.assert_array_equal(venv.step(a)[0], heavy.step(a)[0])
    heavy.close()
    rnd = gym.make_vec(env_id, num_envs=n, randomize={"vehicle.mass": 0.2})
    rnd.reset(seed=2)
    m_inv = np.asarray(rnd.unwrapped._state.task.consts.M_inv)
    assert m_inv.shape == (n, 6, 6) and not np.allclose(m_inv[0], m_inv[1])
    venv.close(), rnd.close(), env.close()


def test_carry_benchmark_prints_every_variant(capsys):
    """``python -m sixdof.benchmarks.envs --carry`` builds the default carry and each alternative and prints them."""
    from sixdof.benchmarks.carry import compare_carry

    compare_carry([ENV_ID], [3], repeats=1, min_time=0.01)
    table = capsys.readouterr().out.splitlines()[-1]
    assert table.split("|")[1].strip() == ENV_ID and "(packed)" in table and table.count("x)") == 2


def test_single_env_step_counter_is_exact_past_float32():
    """The single JAX env carries its int32 step counter in its own packed array: it counts exactly past 2^24,
    where a float32 vector (ravel_pytree's common dtype) would stop counting."""
    env = gym.make(ENV_ID, max_episode_steps=None, disable_env_checker=True).unwrapped
    env.reset(seed=0)
    st = env.state
    env._flat = env._packer.pack(st._replace(t=jnp.asarray(2**24 + 1, dtype=st.t.dtype)))
    env._state = None
    env.step(np.zeros(4, np.float32))
    assert int(env.state.t) == 2**24 + 2


F32_SCRIPT = r'''
import warnings
warnings.filterwarnings("error", message="Explicitly requested dtype")  # a float64 leaf packed in float32
import jax, numpy as np, gymnasium as gym, sixdof
assert not jax.config.jax_enable_x64
from sixdof.envs.registration import ENV_IDS
for env_id in sorted(ENV_IDS):
    env = gym.make(env_id)
    obs, _ = env.reset(seed=3)
    venv = gym.make_vec(env_id, num_envs=2)
    vobs, _ = venv.reset(seed=2)
    rng = np.random.default_rng(0)
    for _ in range(20):
        a = rng.uniform(-1, 1, (2,) + env.action_space.shape).astype(np.float32)
        obs, r, te, tr, info = env.step(a[1])
        vobs, vr, vte, vtr, vinfo = venv.step(a)
        assert obs.dtype == np.float32 and vobs.dtype == np.float32
        np.testing.assert_allclose(vobs[1], obs, rtol=1e-4, atol=1e-4)  # sub-env 1 == the single env, seed + 1
        if te or tr:
            break
    assert int(env.unwrapped.state.t) >= 1 and str(env.unwrapped.state.t.dtype) == "int32"
print("ok")
'''


def test_float32_envs_run_and_agree():
    """The default precision (float32, no JAX_ENABLE_X64) as users run it, for every id: the single env and the
    packed vector carry step, sub-env i equals the single env at seed + i, and no float64 leaf is packed."""
    env = {**os.environ, "JAX_ENABLE_X64": "0"}
    proc = subprocess.run([sys.executable, "-c", F32_SCRIPT], capture_output=True, text=True, timeout=600, env=env)
    assert proc.returncode == 0 and proc.stdout.strip().endswith("ok"), proc.stderr[-3000:]


def test_vector_step_leaves_reductions_to_xla_and_keeps_the_values():
    """On the CPU the vector step compiles without YNNPACK reduction fusions (envs.compile_cache.vector_compiler_options),
    and it gives what the same step compiled with XLA's defaults gives."""
    import jax
    import jax.numpy as jnp

    from sixdof.envs.compile_cache import _VECTOR_CPU_OPTIONS, vector_compiler_options

    opts = vector_compiler_options()
    if jax.default_backend() != "cpu" or not opts:
        pytest.skip("not a CPU backend whose XLA takes the option")
    assert opts == _VECTOR_CPU_OPTIONS
    n = 1024  # XLA's cost model gives YNNPACK the reductions from about this batch size on
    venv = gym.make_vec("QuadHover-v0", num_envs=n)
    venv.reset(seed=0)
    u = venv.unwrapped
    args = (u._keys, u._packed_state, u._needs_reset, jnp.zeros((n, 4)), u._params_packed, u._limit_dev)
    ours = u._packed_step()
    default = jax.jit(ours.__wrapped__)  # the same step function, XLA's default options

    def ynn_reductions(fn):
        text = fn.lower(*args).compile().as_text()
        return [ln for ln in text.splitlines() if "__ynn_fusion" in ln and "reduce_" in ln]

    assert ynn_reductions(ours) == []
    assert len(ynn_reductions(default)) > 0  # the defaults do use them (else the option would do nothing)
    for a, b in zip(jax.tree_util.tree_leaves(ours(*args)), jax.tree_util.tree_leaves(default(*args))):
        np.testing.assert_allclose(np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64), rtol=1e-12, atol=1e-12)
    venv.close()

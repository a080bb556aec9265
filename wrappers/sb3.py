"""Expose a batched sixdof vector env as a Stable-Baselines3 ``VecEnv``.

SB3 resets finished sub-envs immediately and expects the last observation of an episode in
``infos[i]["terminal_observation"]``; the adapter therefore runs the native vector env in ``SAME_STEP``
autoreset mode (one jitted call for the whole batch per step) and translates its outputs.
"""

from __future__ import annotations

from typing import Any, Sequence, cast

import gymnasium as gym
import numpy as np

__all__ = ["SB3VecEnvAdapter", "make_sb3_vec_env"]

try:
    from stable_baselines3.common.vec_env.base_vec_env import VecEnv
except ImportError:  # pragma: no cover - SB3 is the [rl] extra
    VecEnv = object  # type: ignore[assignment,misc]


class SB3VecEnvAdapter(VecEnv):  # type: ignore[misc,valid-type]
    """SB3 ``VecEnv`` over a native :class:`~sixdof.envs.vector_shell.SixDofVectorEnv`.

    Example:
        >>> import gymnasium as gym, sixdof
        >>> from sixdof.wrappers import SB3VecEnvAdapter
        >>> venv = SB3VecEnvAdapter(gym.make_vec("QuadHover-v0", num_envs=8, autoreset_mode=gym.vector.AutoresetMode.SAME_STEP))
        >>> obs = venv.reset()
        >>> obs.shape
        (8, 25)

    Episode ends report ``dones[i] = True``, ``infos[i]["terminal_observation"]`` and
    ``infos[i]["TimeLimit.truncated"]`` (True for time-limit or divergence truncation, as SB3 expects);
    the env's scalar metrics (``position_error``, ...) are copied into each ``infos[i]``.
    """

    def __init__(self, venv: gym.vector.VectorEnv):
        if VecEnv is object:
            raise ImportError("SB3VecEnvAdapter needs stable-baselines3: pip install 'sixdof[rl]'")
        mode = venv.metadata.get("autoreset_mode")
        if mode != gym.vector.AutoresetMode.SAME_STEP:
            raise ValueError(
                "SB3VecEnvAdapter needs a vector env in SAME_STEP autoreset mode: "
                "gym.make_vec(id, num_envs=N, autoreset_mode=gym.vector.AutoresetMode.SAME_STEP)"
            )
        self.venv = venv
        super().__init__(venv.num_envs, venv.single_observation_space, venv.single_action_space)
        self._actions: np.ndarray | None = None
        self._seed: int | None = None
        self.render_mode = getattr(venv, "render_mode", None)

    def reset(self) -> np.ndarray:
        obs, _ = self.venv.reset(seed=self._seed)
        self._seed = None
        self.reset_infos = [{} for _ in range(self.num_envs)]
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions, dtype=np.float32)

    def step_wait(self):
        obs, rew, term, trunc, info = self.venv.step(self._actions)
        dones = term | trunc
        # one tolist() per key (Python floats / bools), then one dict per sub-env: ~3x faster than indexing
        # each array per sub-env, which dominated the step time at 1024 sub-envs
        scalars = {k: np.asarray(v, dtype=bool if v.dtype == bool else np.float64).tolist()
                   for k, v in info.items() if not k.startswith("_") and k not in ("final_obs", "state")}
        keys = list(scalars)
        infos = [dict(zip(keys, row)) for row in zip(*scalars.values())] if keys else \
            [{} for _ in range(self.num_envs)]
        for i in np.flatnonzero(dones).tolist():
            infos[i]["terminal_observation"] = info["final_obs"][i]
            infos[i]["TimeLimit.truncated"] = bool(trunc[i] and not term[i])
        return obs, rew.astype(np.float32), dones, infos

    def seed(self, seed: int | None = None) -> Sequence[None | int]:
        self._seed = seed
        return [None if seed is None else seed + i for i in range(self.num_envs)]

    def close(self) -> None:
        self.venv.close()

    def get_attr(self, attr_name: str, indices: Any = None) -> list[Any]:
        value = getattr(self.venv, attr_name)
        return [value for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: Any = None) -> None:
        setattr(self.venv, attr_name, value)

    def env_method(self, method_name: str, *method_args: Any, indices: Any = None, **method_kwargs: Any) -> list[Any]:
        result = getattr(self.venv, method_name)(*method_args, **method_kwargs)
        return [result for _ in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class: type, indices: Any = None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        frame = cast("np.ndarray | None", self.venv.render())  # rgb_array mode: one frame (or None)
        return [frame] + [None] * (self.num_envs - 1)


def make_sb3_vec_env(env_id: str, num_envs: int, seed: int | None = None, **kwargs: Any) -> SB3VecEnvAdapter:
    """``gym.make_vec(env_id, num_envs, SAME_STEP)`` wrapped for SB3, seeded with ``seed`` (sub-env i: seed + i)."""
    venv = gym.make_vec(env_id, num_envs=num_envs, autoreset_mode=gym.vector.AutoresetMode.SAME_STEP, **kwargs)
    adapter = SB3VecEnvAdapter(venv)
    if seed is not None:
        adapter.seed(seed)
    return adapter

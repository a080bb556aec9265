"""Observation and action delays of a whole number of control steps (single and vector envs)."""

from __future__ import annotations

from collections import deque
from typing import Any, cast

import gymnasium as gym
import numpy as np

__all__ = ["ActionDelay", "ObservationDelay", "VectorActionDelay", "VectorObservationDelay"]


def _check_k(k: int) -> int:
    if int(k) != k or k < 0:
        raise ValueError(f"delay steps must be a non-negative integer, got {k!r}")
    return int(k)


class ActionDelay(gym.Wrapper):
    """Apply each action ``steps`` control steps late (a transport delay in the actuation path).

    Until ``steps`` actions have been given after a reset, ``initial_action`` (default: zeros) is applied.

    Example:
        >>> import gymnasium as gym, sixdof
        >>> from sixdof.wrappers import ActionDelay
        >>> env = ActionDelay(gym.make("QuadHover-v0"), steps=2)
        >>> _ = env.reset(seed=0)
        >>> _ = env.step(env.action_space.sample())
        >>> env.applied_action.tolist()  # the first two steps apply the initial action
        [0.0, 0.0, 0.0, 0.0]
    """

    def __init__(self, env: gym.Env, steps: int, initial_action: Any = None):
        super().__init__(env)
        self.steps = _check_k(steps)
        shape = cast(tuple[int, ...], env.action_space.shape)  # a Box: shape is never None
        self.initial_action = np.zeros(shape, np.float32) if initial_action is None else np.asarray(initial_action, np.float32)
        if self.initial_action.shape != shape:
            raise ValueError(f"initial_action must have shape {shape}, got {self.initial_action.shape}")
        self._queue: deque = deque()
        self.applied_action = self.initial_action

    def reset(self, **kwargs: Any):
        self._queue = deque([self.initial_action] * self.steps)
        return self.env.reset(**kwargs)

    def step(self, action: Any):
        a = np.asarray(action, dtype=np.float32)
        if a.shape != self.env.action_space.shape or not np.all(np.isfinite(a)):
            raise ValueError(f"action must be finite with shape {self.env.action_space.shape}, got {action!r}")
        self._queue.append(a)
        self.applied_action = self._queue.popleft()
        return self.env.step(self.applied_action)


class ObservationDelay(gym.Wrapper):
    """Return the observation of ``steps`` control steps ago (the reset observation fills the start).

    ``info`` stays current (it holds the privileged truth).

    Example:
        >>> import gymnasium as gym, numpy as np, sixdof
        >>> from sixdof.wrappers import ObservationDelay
        >>> env = ObservationDelay(gym.make("QuadHover-v0"), steps=3)
        >>> obs0, _ = env.reset(seed=0)
        >>> obs1, *_ = env.step(env.action_space.sample())
        >>> bool(np.array_equal(obs0, obs1))
        True
    """

    def __init__(self, env: gym.Env, steps: int):
        super().__init__(env)
        self.steps = _check_k(steps)
        self._queue: deque = deque()

    def reset(self, **kwargs: Any):
        obs, info = self.env.reset(**kwargs)
        self._queue = deque([obs] * (self.steps + 1), maxlen=self.steps + 1)
        return obs, info

    def step(self, action: Any):
        obs, r, term, trunc, info = self.env.step(action)
        self._queue.append(obs)
        return self._queue[0], r, term, trunc, info


class VectorActionDelay(gym.vector.VectorWrapper):
    """:class:`ActionDelay` for a vector env: sub-envs that start a new episode restart their queue.

    Works with ``NEXT_STEP`` autoreset (the step after an episode end is that sub-env's reset step).
    """

    def __init__(self, env: gym.vector.VectorEnv, steps: int):
        super().__init__(env)
        self.steps = _check_k(steps)
        self._buf: Any = None  # np.ndarray once reset() ran
        self._ended: Any = None  # (num_envs,) bool np.ndarray once reset() ran

    def reset(self, **kwargs: Any):
        obs, info = self.env.reset(**kwargs)
        self._buf = np.zeros((self.steps,) + cast(tuple[int, ...], self.env.action_space.shape), np.float32)
        self._ended = np.zeros(self.num_envs, dtype=bool)
        return obs, info

    def step(self, actions: Any):
        a = np.asarray(actions, dtype=np.float32)
        self._buf[:, self._ended] = 0.0  # sub-envs resetting now start with an empty (zero) queue
        if self.steps:
            applied = self._buf[0].copy()
            self._buf = np.concatenate([self._buf[1:], a[None]], axis=0)
        else:
            applied = a
        obs, r, term, trunc, info = self.env.step(applied)
        self._ended = term | trunc
        return obs, r, term, trunc, info


class VectorObservationDelay(gym.vector.VectorWrapper):
    """:class:`ObservationDelay` for a vector env (``NEXT_STEP`` autoreset)."""

    def __init__(self, env: gym.vector.VectorEnv, steps: int):
        super().__init__(env)
        self.steps = _check_k(steps)
        self._buf: Any = None  # np.ndarray once reset() ran
        self._ended: Any = None  # (num_envs,) bool np.ndarray once reset() ran

    def reset(self, **kwargs: Any):
        obs, info = self.env.reset(**kwargs)
        self._buf = np.repeat(obs[None], self.steps + 1, axis=0)
        self._ended = np.zeros(self.num_envs, dtype=bool)
        return obs, info

    def step(self, actions: Any):
        obs, r, term, trunc, info = self.env.step(actions)
        self._buf = np.concatenate([self._buf[1:], obs[None]], axis=0)
        if self._ended.any():  # these sub-envs just reset: their history restarts from the reset observation
            self._buf[:, self._ended] = obs[self._ended]
        self._ended = term | trunc
        return self._buf[0].copy(), r, term, trunc, info

"""Observation wrappers: sensor dropout and an observation history for partial observability."""

from __future__ import annotations

from collections import deque
from typing import Any, Sequence, cast

import gymnasium as gym
import numpy as np
from gymnasium import spaces

__all__ = ["SensorDropout", "ObservationHistory"]


class SensorDropout(gym.Wrapper):
    """Drop groups of observation entries (one sensor each) with probability ``p`` per step.

    A dropped group holds its last delivered value (``mode="hold"``) or reads zero (``mode="zero"``).
    ``groups`` is a list of index lists (default: every entry on its own). Draws come from
    ``self.rng`` (a numpy Generator) (seeded by ``reset(seed=...)``); ``info["dropped"]`` flags the dropped groups.

    Example:
        >>> import gymnasium as gym, sixdof
        >>> from sixdof.wrappers import SensorDropout
        >>> env = SensorDropout(gym.make("QuadHover-v0"), p=0.5, groups=[[0, 1, 2], [15, 16, 17]])
        >>> _ = env.reset(seed=0)
        >>> obs, r, term, trunc, info = env.step(env.action_space.sample())
        >>> info["dropped"].shape
        (2,)
    """

    def __init__(self, env: gym.Env, p: float, groups: Sequence[Sequence[int]] | None = None, mode: str = "hold"):
        super().__init__(env)
        if not 0.0 <= float(p) <= 1.0:
            raise ValueError(f"dropout probability p must be in [0, 1], got {p}")
        if mode not in ("hold", "zero"):
            raise ValueError(f"mode must be 'hold' or 'zero', got {mode!r}")
        n = int(np.prod(cast(tuple[int, ...], env.observation_space.shape)))  # a Box: shape is never None
        self.groups = [np.asarray(g, dtype=int) for g in (groups if groups is not None else [[i] for i in range(n)])]
        for g in self.groups:
            if g.size == 0 or g.min() < 0 or g.max() >= n:
                raise ValueError(f"dropout group {g.tolist()} has indices outside the observation (size {n})")
        self.p = float(p)
        self.mode = mode
        self._last: np.ndarray | None = None
        self.rng: np.random.Generator | None = None

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        if seed is not None:
            self.rng = np.random.default_rng(seed)
        elif self.rng is None:
            self.rng = np.random.default_rng(int(self.env.unwrapped.np_random.integers(2**63 - 1)))
        obs, info = self.env.reset(seed=seed, options=options)
        self._last = obs.copy()
        return obs, info

    def step(self, action: Any):
        obs, r, term, trunc, info = self.env.step(action)
        rng, last = cast(np.random.Generator, self.rng), cast(np.ndarray, self._last)  # both set by reset()
        dropped = rng.uniform(size=len(self.groups)) < self.p
        out = obs.copy()
        for g, d in zip(self.groups, dropped):
            if d:
                out[g] = last[g] if self.mode == "hold" else 0.0
        self._last = out.copy()
        info["dropped"] = dropped
        return out, r, term, trunc, info


class ObservationHistory(gym.Wrapper):
    """Concatenate the last ``length`` observations (oldest first) into one flat Box observation.

    After a reset the history is filled with the reset observation.

    Example:
        >>> import gymnasium as gym, sixdof
        >>> from sixdof.wrappers import ObservationHistory
        >>> env = ObservationHistory(gym.make("QuadHover-v0"), length=4)
        >>> env.observation_space.shape
        (100,)
    """

    def __init__(self, env: gym.Env, length: int):
        super().__init__(env)
        if int(length) != length or length < 1:
            raise ValueError(f"history length must be a positive integer, got {length!r}")
        self.length = int(length)
        box = cast(spaces.Box, env.observation_space)  # the sixdof envs observe a flat Box
        self.observation_space = spaces.Box(np.tile(box.low.ravel(), self.length), np.tile(box.high.ravel(), self.length),
                                            dtype=box.dtype)
        self._hist: deque = deque(maxlen=self.length)

    def reset(self, **kwargs: Any):
        obs, info = self.env.reset(**kwargs)
        self._hist = deque([obs.ravel()] * self.length, maxlen=self.length)
        return np.concatenate(self._hist), info

    def step(self, action: Any):
        obs, r, term, trunc, info = self.env.step(action)
        self._hist.append(obs.ravel())
        return np.concatenate(self._hist), r, term, trunc, info

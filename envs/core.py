"""The functional task interface shared by every sixdof environment.

A *task* is a set of pure functions over explicit pytrees (gymnax / Gymnasium ``phys2d`` style): the same
code runs with numpy (single env, ``backend="numpy"``) and with JAX (jitted single env and the vmapped
vector env). Randomness enters only as explicit standard-normal and uniform sample arrays that the shells
draw from a seeded ``numpy.random.Generator`` or from a JAX key, so a seed fixes the whole trajectory,
including disturbances and sensor noise.

Actions are always normalised to ``[-1, 1]`` and rescaled inside the task.
"""

from __future__ import annotations

from typing import Any, Mapping, NamedTuple, Protocol, runtime_checkable

Array = Any

__all__ = ["StepResult", "Task", "NoiseSizes"]


class NoiseSizes(NamedTuple):
    """How many standard-normal and uniform(0, 1) samples a reset or a step consumes."""

    normal: int
    uniform: int


class StepResult(NamedTuple):
    """What :meth:`Task.step` returns (all leaves are arrays; ``info`` values are scalars)."""

    state: Any
    obs: Array
    reward: Array
    terminated: Array
    info: Mapping[str, Array]


@runtime_checkable
class Task(Protocol):
    """Pure functional core of an environment.

    Attributes:
        obs_size: length of the (flat, float) observation vector.
        action_size: length of the normalised action vector.
        info_keys: names of the scalar metrics returned in ``StepResult.info`` (fixed for the task).
        obs_low, obs_high: bounds for the observation Box (may be +-inf).

    Optional: a task whose state caches parameter-derived terms (mass matrix inverses, ...) names that state
    field ``constants_field`` and rebuilds it with ``constants(params, xp)``. The native vector env then keeps
    no per-sub-env copy of it when all sub-envs share the nominal parameters (no randomisation): it computes
    the field once per parameter set and passes it to its jitted step, instead of carrying (and copying) N
    identical copies.
    """

    obs_size: int
    action_size: int
    info_keys: tuple[str, ...]

    def default_params(self) -> Any:
        """The nominal parameter pytree (vehicle, disturbances, sensors, task settings)."""

    def reset_noise(self, params: Any) -> NoiseSizes:
        """Samples consumed by :meth:`reset`."""

    def step_noise(self, params: Any) -> NoiseSizes:
        """Samples consumed by :meth:`step`."""

    def reset(self, params: Any, normal: Array, uniform: Array) -> tuple[Any, Array]:
        """Initial state and its first observation."""

    def step(self, state: Any, action: Array, params: Any, normal: Array, uniform: Array) -> StepResult:
        """Advance one control period with a normalised action in [-1, 1]."""

    def diverged(self, state: Any, params: Any) -> Array:
        """True when the state is non-finite or physically absurd (checked after every step)."""

    def truth(self, state: Any) -> Array:
        """Privileged ground-truth vector (reported in ``info["state"]``)."""

    def render_data(self, state: Any, params: Any) -> Mapping[str, Array]:
        """Arrays the renderer draws: ``position`` (3,), ``attitude`` quaternion, ``target`` (3,)."""

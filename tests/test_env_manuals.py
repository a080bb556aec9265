"""Every env's class docstring is its user manual (Gymnasium's cartpole layout): the sections in order, the
action clipping stated, and the reset options listed; unknown reset options raise naming the bad key."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import sixdof  # noqa: F401  (registers the ids)
from sixdof.envs.shell import RESET_OPTIONS

IDS = [e for e in gym.registry if e.startswith(("Quad", "AUV", "ROV")) and e.endswith("-v0")]
SECTIONS = ("Description:", "Action Space:", "Observation Space", "Rewards", "Episode End:", "Arguments",
            "Reset options", "Version History:")  # in this order; "Starting State:" anywhere after the spaces


def _classes(env_id: str) -> list[type]:
    spec = gym.registry[env_id]
    out = []
    for point in (spec.entry_point, spec.vector_entry_point):
        assert isinstance(point, str), (env_id, point)
        module, name = point.split(":")
        out.append(getattr(__import__(module, fromlist=[name]), name))
    return out


@pytest.mark.parametrize("env_id", IDS)
def test_manual_sections_in_order(env_id):
    for cls in _classes(env_id):
        doc = cls.__doc__ or ""
        at = [doc.find("\n    " + s) for s in SECTIONS]
        missing = [s for s, i in zip(SECTIONS, at) if i < 0]
        assert not missing, f"{cls.__name__}: no section {missing}"
        assert at == sorted(at), f"{cls.__name__}: sections out of order {dict(zip(SECTIONS, at))}"
        assert doc.find("\n    Starting State:") > at[2], f"{cls.__name__}: no Starting State after the spaces"
        actions = doc[at[1]:at[2]]
        assert "clip" in actions.lower(), f"{cls.__name__}: the Action Space section does not say how actions are clipped"


@pytest.mark.parametrize("env_id", IDS)
def test_manual_lists_the_reset_options_the_env_takes(env_id):
    env = gym.make(env_id, backend="numpy")
    allowed = RESET_OPTIONS + tuple(getattr(env.unwrapped.task, "reset_options", ()))
    doc = type(env.unwrapped).__doc__ or ""
    section = doc[doc.index("\n    Reset options"):doc.index("\n    Version History:")]
    for key in allowed:
        assert f'"{key}"' in section, f"{env_id}: reset option {key!r} not in the manual"
    with pytest.raises(ValueError, match=r"unknown reset option.*'colour'.*allowed.*'params'"):
        env.unwrapped.reset(seed=0, options={"colour": "red"})  # (the wrappers stay unaware of the failed reset)
    env.reset(seed=0, options={"params": env.unwrapped.params})  # a listed option is taken
    assert np.isfinite(env.step(np.zeros(env.action_space.shape, np.float32))[1])


@pytest.mark.parametrize("env_id", IDS)
def test_manual_arguments_section_names_every_keyword(env_id):
    import inspect

    env = gym.make(env_id, backend="numpy").unwrapped
    doc = type(env).__doc__ or ""
    arguments = doc[doc.index("\n    Arguments"):doc.index("\n    Reset options")]
    names = []
    for fn in (type(env).__init__, type(env.task).__init__):
        names += [p.name for p in inspect.signature(fn).parameters.values()
                  if p.name != "self" and p.kind not in (p.VAR_KEYWORD, p.VAR_POSITIONAL)]
    assert len(names) > 10
    missing = [n for n in names if n not in arguments]
    assert not missing, f"{env_id}: keyword arguments not in the Arguments section: {missing}"

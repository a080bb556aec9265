"""Replay a policy in an env and write a GIF of the env's ``rgb_array`` renderer.

Usage::

    python -m sixdof.baselines.enjoy --env QuadHover-v0 --policy runs/ppo/QuadHover-v0_s0/best_policy.zip --out hover.gif
    python -m sixdof.baselines.enjoy --env AUVDepth-v0 --policy pid --out depth.gif --seed 3 --steps 300

``--policy`` is a zip written by :mod:`sixdof.baselines.train` (its env id is the default ``--env``) or ``pid``
(the tuned PID, :func:`sixdof.baselines.agent.make_pid`). One episode from ``env.reset(seed=--seed)`` runs for
``--steps`` steps (default: the env's ``max_episode_steps``) or to its end; every ``--every``-th step is drawn
(default: about real time at ``--fps`` 25, at most ~150 frames). The GIF plays at real time (frame duration =
every x dt) unless ``--fps`` is given. Frames are written with Pillow (a matplotlib dependency).
``--env-kwargs`` has the syntax of ``train`` and ``evaluate``. A user error (unknown env id, env kwarg, missing or
mismatched policy, an output that is not ``.gif``) is one line on stderr and exit status 2.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path
from typing import Any, Sequence

import numpy as np

__all__ = ["enjoy", "write_gif", "main"]

MAX_FRAMES = 150


def write_gif(frames: Sequence[np.ndarray], path: str | Path, frame_ms: float) -> Path:
    """Write uint8 RGB ``frames`` (H, W, 3) as a looping GIF with ``frame_ms`` per frame (Pillow)."""
    from PIL import Image

    if not frames:
        raise ValueError("no frames to write")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    images = [Image.fromarray(np.asarray(f, dtype=np.uint8)[..., :3]) for f in frames]
    images[0].save(path, save_all=True, append_images=images[1:], duration=max(int(round(frame_ms)), 20), loop=0,
                   optimize=False)
    return path


def enjoy(env_id: str, policy: Any, out: str | Path, seed: int = 0, steps: int | None = None,
          every: int | None = None, fps: float | None = None, env_kwargs: dict[str, Any] | None = None,
          verbose: bool = True) -> dict[str, Any]:
    """Run one episode of ``policy`` (an agent with ``reset()``/``act(obs)``, or ``"pid"``) in
    ``gymnasium.make(env_id, render_mode="rgb_array", **env_kwargs)`` and write the GIF ``out``.

    Returns {"path", "frames", "steps", "every", "frame_ms", "return", "terminated"}."""
    import gymnasium as gym

    import sixdof  # noqa: F401  (registers the ids)

    from sixdof.baselines.evaluate import policy_observation_kwargs

    env = gym.make(env_id, render_mode="rgb_array", **{**policy_observation_kwargs(policy), **dict(env_kwargs or {})})
    try:
        if isinstance(policy, str) and policy.lower() == "pid":
            from sixdof.baselines.agent import make_pid

            agent = make_pid(env)
        else:
            agent = policy
        dt = float(getattr(env.unwrapped, "params").dt)
        n = int(steps if steps is not None else (env.spec.max_episode_steps if env.spec else 500) or 500)
        rate = float(fps) if fps else float(env.metadata.get("render_fps", 25))
        if every is None:
            every = max(1, int(round(1.0 / (dt * rate))), math.ceil(n / MAX_FRAMES))
        every = max(int(every), 1)
        frame_ms = 1000.0 / float(fps) if fps else 1000.0 * every * dt
        obs, _ = env.reset(seed=int(seed))
        if hasattr(agent, "reset"):
            agent.reset()
        frames: list[Any] = [env.render()]
        total, t, term = 0.0, 0, False
        for t in range(1, n + 1):
            obs, r, term, trunc, _ = env.step(np.asarray(agent.act(obs), dtype=np.float32).reshape(env.action_space.shape))
            total += float(r)
            if t % every == 0 or term or trunc:
                frames.append(env.render())
            if term or trunc:
                break
    finally:
        env.close()
    path = write_gif(frames, out, frame_ms)
    if verbose:
        end = " (episode ended)" if term else ""
        print(f"wrote {path}: {len(frames)} frames, {t} steps{end}, every {every} steps, {frame_ms:.0f} ms/frame, "
              f"return {total:.1f}")
    return {"path": path, "frames": len(frames), "steps": t, "every": every, "frame_ms": frame_ms, "return": total,
            "terminated": bool(term)}


def _parser():
    from sixdof.baselines.train import ENV_KWARGS_HELP, OneLineParser, known_env_ids

    p = OneLineParser(prog="python -m sixdof.baselines.enjoy", description=__doc__.split("\n\n")[0],
                      epilog="env ids: " + ", ".join(known_env_ids()))
    p.add_argument("--env", default=None, help="env id (default: the one the policy zip was trained on)")
    p.add_argument("--policy", required=True, metavar="ZIP|pid", help="policy zip from train, or 'pid'")
    p.add_argument("--out", required=True, metavar="GIF", help="output .gif path")
    p.add_argument("--seed", type=int, default=0, help="reset seed of the episode")
    p.add_argument("--steps", type=int, default=None, help="episode length cap (default: max_episode_steps)")
    p.add_argument("--every", type=int, default=None, help="draw every N-th step (default: ~real time, <= 150 frames)")
    p.add_argument("--fps", type=float, default=None, help="GIF frame rate (default: real time)")
    p.add_argument("--env-kwargs", nargs="*", default=[], metavar="KEY=VALUE", help=ENV_KWARGS_HELP)
    return p


def _main(argv: list[str]) -> dict[str, Any]:
    from sixdof.baselines.evaluate import check_policy
    from sixdof.baselines.train import CLIError, check_env_id, check_env_kwargs, parse_env_kwargs

    args = _parser().parse_args(argv)
    if Path(args.out).suffix.lower() != ".gif":
        raise CLIError(f"--out {args.out}: must end in .gif")
    if args.steps is not None and args.steps < 1:
        raise CLIError(f"--steps must be >= 1, got {args.steps}")
    if args.every is not None and args.every < 1:
        raise CLIError(f"--every must be >= 1, got {args.every}")
    if args.fps is not None and not args.fps > 0:
        raise CLIError(f"--fps must be > 0, got {args.fps}")
    is_pid = args.policy.lower() == "pid"
    if args.env is not None:
        check_env_id(args.env)
    elif is_pid:
        raise CLIError("--policy pid needs --env ID")
    env_id = args.env
    if is_pid:
        policy: Any = "pid"
    else:
        policy = check_policy(args.policy, env_id)
        if env_id is None:
            env_id = policy.env_id
            if env_id is None:
                raise CLIError(f"--policy {args.policy}: the zip does not say its env id; pass --env ID")
            check_env_id(env_id)
            check_policy(args.policy, env_id)
    env_kwargs = check_env_kwargs(env_id, parse_env_kwargs(args.env_kwargs), exclude=("render_mode",))
    if is_pid:
        from sixdof.baselines.agent import agent_class

        try:
            agent_class(env_id)
        except ValueError as exc:
            raise CLIError(f"--policy pid: {exc}") from None
    return enjoy(env_id, policy, args.out, seed=args.seed, steps=args.steps, every=args.every, fps=args.fps,
                 env_kwargs=env_kwargs)


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    """The CLI (see the module docstring); a user error is one line on stderr and exit status 2."""
    from sixdof.baselines.train import run_cli

    argv = list(sys.argv[1:] if argv is None else argv)
    return run_cli("python -m sixdof.baselines.enjoy", lambda: _main(argv))


if __name__ == "__main__":
    main()

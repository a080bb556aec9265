"""Reproducible gain tuning of the cascaded PID baselines: optimisation over seeded episodes.

Procedure (``python -m sixdof.baselines.tuning --env QuadHover-v0 --seed 0 --out baselines/gains/QuadHover-v0.json``):

1. Build the env (``gymnasium.make_vec(env_id, n_episodes, **kwargs)``, the native JAX vector env) and the
   agent from the env's *nominal* parameters; start from the agent's documented analytic gains
   (``Agent.analytic_gains(params)``, loop shaping by bandwidth separation).
2. Tuning knobs: one multiplicative factor per loop (``Agent.SCALE_GROUPS``: e.g. rate, attitude, velocity,
   position for the quadcopter). A factor ``s`` multiplies the loop's proportional gains by ``s`` and its
   integral gains by ``s^2`` (the loop's bandwidth scales by ``s``, its shape stays). The search runs over
   ``log s`` in ``[-LOG_BOUND, LOG_BOUND]``.
3. Cost of a gain set (common random numbers: the same ``n_episodes`` seeds ``1000 seed + i`` every
   evaluation, so the cost is a deterministic function of the gains)::

       J = mean over episodes and steps of  sum_k rho((e_k / s_k)^2)  +  w_time  +  w_du |a_t - a_{t-1}|^2
           + FAIL_PENALTY x (1 + fraction of the episode lost) for an episode that terminates early
             (crash, flip, out of bounds, broach) or diverges,

   with the task's tracking errors ``e_k`` from ``info`` and their scales ``s_k`` (:data:`TASKS`),
   ``rho(x) = x`` (quadratic) or, for tasks with large reference steps whose slew is actuator-limited (the AUV
   tasks), the Cauchy loss ``rho(x) = log(1 + x)``, so that the settling near the target, not the unavoidable
   slew, dominates the cost; ``w_time`` (QuadWaypoint) charges every step before the last waypoint; success
   terminations (all waypoints reached) are not penalised and, for waypoint tasks, the error of the steps
   after success counts as zero (finishing early pays).
4. Minimise J with Nelder-Mead (scipy.optimize.minimize, ``maxfev = --iters``, initial simplex of +-0.3 in
   log s), then write the tuned gains with the date, the command line, the seeds, the costs before and after,
   the factors and the run time to ``--out``. :func:`sixdof.baselines.make_pid` loads that file.

Rerun it for other vehicle parameters with env kwargs, e.g.
``--kwargs '{"vehicle": "iris"}' --out my_iris_gains.json`` and ``make_pid(env, gains="my_iris_gains.json")``.
"""

from __future__ import annotations

import datetime as _dt
import json
import math
import shlex
import sys
import time
from pathlib import Path
from typing import Any, Mapping, cast

import numpy as np

__all__ = ["TASKS", "rollout", "batched_rollout", "episode_metrics", "tune", "main"]

LOG_BOUND = 1.5
FAIL_PENALTY = 50.0

#: Per env id: cost terms {info key: scale}, action-smoothness weight, and the key/tolerance/check time used
#: for the reported metrics (settling time = first time after which the error stays below the tolerance).
TASKS: dict[str, dict[str, Any]] = {
    "QuadHover-v0": dict(cost={"position_error": 0.1}, w_du=2.0, error="position_error", tol=0.1, t_check=3.0),
    "QuadWaypoint-v0": dict(cost={"position_error": 0.15}, loss="cauchy", w_time=1.0, w_du=2.0,
                            error="position_error", tol=0.15, t_check=None, success=True),
    "QuadTrack-v0": dict(cost={"position_error": 0.1}, w_du=2.0, error="position_error", tol=0.15, t_check=4.0),
    "AUVDepth-v0": dict(cost={"depth_error": 0.5}, loss="cauchy", w_du=0.5, error="depth_error", tol=0.5,
                        t_check=None),
    "AUVHeading-v0": dict(cost={"heading_error": 0.1}, loss="cauchy", w_du=0.5, error="heading_error", tol=0.1,
                          t_check=None),
    "AUVWaypoint-v0": dict(cost={"cross_track_error": 2.0, "depth_error": 1.0}, loss="cauchy", w_du=0.5,
                           error="cross_track_error", tol=2.0, t_check=None, success=True),
    "ROVStationKeep-v0": dict(cost={"position_error": 0.3, "heading_error": 0.1}, w_du=0.5, error="position_error",
                              tol=0.3, t_check=None),
}


# --------------------------------------------------------------------------------------------------
# Rollouts
# --------------------------------------------------------------------------------------------------

def rollout(env: Any, agent: Any, seed: int, steps: int | None = None) -> dict[str, np.ndarray]:
    """One episode of ``agent`` in a single env; returns per-step info arrays, actions, rewards, ``done_at``."""
    obs, _ = env.reset(seed=seed)
    agent.reset()
    rec: dict[str, list] = {"action": [], "reward": []}
    n = steps if steps is not None else (env.spec.max_episode_steps if env.spec else 1000)
    term = trunc = False
    info: dict[str, Any] = {}
    for _ in range(int(n)):
        a = agent.act(obs)
        obs, r, term, trunc, info = env.step(a)
        rec["action"].append(a)
        rec["reward"].append(r)
        for k, v in info.items():  # scalar info values, flags (np.bool_) as 0/1
            if np.ndim(v) == 0 and isinstance(v, (int, float, bool, np.number, np.bool_)):
                rec.setdefault(k, []).append(float(v))
        if term or trunc:
            break
    out = {k: np.asarray(v) for k, v in rec.items()}
    out["terminated"] = np.asarray(bool(term))
    out["diverged"] = np.asarray(bool(info.get("diverged", False)))
    return out


def batched_rollout(venv: Any, agent: Any, seeds: list[int], steps: int) -> dict[str, np.ndarray]:
    """Episodes of ``agent`` in a native vector env, one per seed (consecutive: sub-env i is reset with seeds[0] + i).

    Returns arrays of shape (steps, n) for every scalar ``info`` key plus ``action`` (steps, n, a), ``reward``,
    and per episode ``done_at`` (steps run until its first end, or ``steps``), ``terminated`` and ``diverged``
    (of that end). Data after an episode's end (the autoreset) is masked out by ``valid`` (steps, n).
    """
    n = len(seeds)
    if list(seeds) != list(range(seeds[0], seeds[0] + n)):
        raise ValueError(f"seeds must be consecutive (sub-env i is reset with seeds[0] + i), got {seeds}")
    obs, _ = venv.reset(seed=int(seeds[0]))
    agent.reset()
    done_at = np.full(n, steps)
    term_at = np.zeros(n, dtype=bool)
    div_at = np.zeros(n, dtype=bool)
    alive = np.ones(n, dtype=bool)
    rec: dict[str, list] = {"action": [], "reward": [], "valid": []}
    for t in range(steps):
        a = agent.act(obs)
        obs, r, term, trunc, info = venv.step(a)
        rec["valid"].append(alive.copy())
        rec["action"].append(a)
        rec["reward"].append(r)
        for k, v in info.items():
            if k.startswith("_") or k in ("state", "final_obs"):
                continue
            v = np.asarray(v)
            if v.shape == (n,):
                rec.setdefault(k, []).append(v.astype(np.float64))
        ended = alive & (term | trunc)
        if ended.any():
            done_at[ended] = t + 1
            term_at[ended] = term[ended]
            div_at[ended] = np.asarray(info.get("diverged", np.zeros(n, bool)))[ended]
            alive &= ~ended
        if not alive.any():
            break
    out = {k: np.asarray(v) for k, v in rec.items()}
    out.update(done_at=done_at, terminated=term_at, diverged=div_at)
    return out


def episode_metrics(err: np.ndarray, dt: float, tol: float, t_check: float | None = None) -> dict[str, float]:
    """RMSE, final and max error, settling time (first t after which |err| <= tol for good) of one episode."""
    err = np.abs(np.asarray(err, dtype=np.float64))
    above = np.nonzero(err > tol)[0]
    settle = 0.0 if above.size == 0 else ((above[-1] + 1) * dt if above[-1] + 1 < err.size else math.inf)
    m = {"rmse": float(np.sqrt(np.mean(err**2))), "final": float(err[-1]), "max": float(err.max()),
         "settling_time": float(settle)}
    if t_check is not None:
        k = int(round(t_check / dt))
        m[f"max_after_{t_check:g}s"] = float(err[k:].max()) if k < err.size else math.nan
        m[f"rmse_after_{t_check:g}s"] = float(np.sqrt(np.mean(err[k:] ** 2))) if k < err.size else math.nan
    return m


# --------------------------------------------------------------------------------------------------
# Cost and optimisation
# --------------------------------------------------------------------------------------------------

def cost_of(data: Mapping[str, np.ndarray], spec: Mapping[str, Any], steps: int) -> float:
    valid = data["valid"].astype(np.float64)  # (T, n)
    T, n = valid.shape
    succ = data.get("success")
    track = valid.copy()
    if succ is not None:  # after success, errors do not count (waypoint tasks)
        track = track * (1.0 - np.maximum.accumulate(succ, axis=0))
    c = np.zeros((T, n))
    for key, scale in spec["cost"].items():
        x2 = (data[key] / scale) ** 2
        c += (np.log1p(x2) if spec.get("loss") == "cauchy" else x2) * track
    c += spec.get("w_time", 0.0) * track  # waypoint tasks: every step before success costs (finish early)
    a = data["action"]
    du = np.sum(np.diff(a, axis=0, prepend=a[:1]) ** 2, axis=-1)
    c += spec["w_du"] * du * valid
    per_ep = c.sum(axis=0) / steps
    early = data["done_at"] < steps
    failed = (early & data["terminated"]) | data["diverged"]
    if succ is not None:
        failed &= ~(succ.max(axis=0) > 0.5)
    per_ep = per_ep + FAIL_PENALTY * failed * (1.0 + (steps - data["done_at"]) / steps)
    return float(np.mean(per_ep))


def tune(env_id: str, seed: int = 0, episodes: int = 8, iters: int = 60, steps: int | None = None,
         env_kwargs: Mapping[str, Any] | None = None, groups: list[str] | None = None,
         verbose: bool = True, command: str | None = None) -> dict[str, Any]:
    """Run the tuning procedure (module docstring) and return the gain-file dictionary."""
    import gymnasium as gym
    from scipy.optimize import minimize

    import sixdof  # noqa: F401  (registers the ids)
    from sixdof.baselines.agent import agent_class, scaled_gains, vehicle_tag

    env_kwargs = dict(env_kwargs or {})
    spec = TASKS[env_id]
    cls = agent_class(env_id)
    venv = gym.make_vec(env_id, num_envs=episodes, **env_kwargs)
    uv: Any = venv.unwrapped if hasattr(venv, "unwrapped") else venv  # the native sixdof vector env
    params = uv.params
    if steps is None:
        steps = int(cast(int, gym.spec(env_id).max_episode_steps))  # every sixdof id registers a limit
    seeds = [1000 * seed + i for i in range(episodes)]
    base = {k: float(v) for k, v in cls.analytic_gains(params).items()}
    names = groups or cls.tuning_groups(params)
    history: list[tuple[list[float], float]] = []
    t0 = time.time()

    def evaluate(x: np.ndarray) -> float:
        x = np.clip(np.asarray(x, dtype=np.float64), -LOG_BOUND, LOG_BOUND)
        gains = scaled_gains(base, cls.SCALE_GROUPS, {g: math.exp(v) for g, v in zip(names, x)})
        agent = cls(params, gains)
        with np.errstate(all="ignore"):
            data = batched_rollout(venv, agent, seeds, steps)
        J = cost_of(data, spec, steps)
        history.append(([float(v) for v in x], J))
        if verbose:
            print(f"[{len(history):3d} {time.time() - t0:6.1f}s] J = {J:9.4f}  log s = "
                  + " ".join(f"{g}={v:+.3f}" for g, v in zip(names, x)), flush=True)
        return J

    x0 = np.zeros(len(names))
    J0 = evaluate(x0)
    simplex = np.vstack([x0] + [x0 + 0.3 * np.eye(len(names))[i] for i in range(len(names))])
    res = minimize(evaluate, x0, method="Nelder-Mead",
                   options=dict(maxfev=int(iters), initial_simplex=simplex, xatol=0.01, fatol=1e-4))
    best_x, best_J = min(history, key=lambda h: h[1])
    if best_J > J0:
        best_x, best_J = [0.0] * len(names), J0
    scales = {g: math.exp(v) for g, v in zip(names, best_x)}
    gains = scaled_gains(base, cls.SCALE_GROUPS, scales)
    # report metrics of the tuned and the analytic gains on the tuning seeds
    metrics = {}
    for label, g in (("analytic", base), ("tuned", gains)):
        data = batched_rollout(venv, cls(params, g), seeds, steps)
        metrics[label] = summarize(data, spec, float(params.dt))
    venv.close()
    runtime = time.time() - t0
    return {
        "env_id": env_id,
        "env_kwargs": env_kwargs,
        "vehicle_tag": vehicle_tag(params),
        "agent": f"{cls.__module__}.{cls.__name__}",
        "date": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "command": command,
        "method": "Nelder-Mead on log loop-bandwidth factors, seeded episodes (sixdof.baselines.tuning docstring)",
        "seeds": seeds,
        "steps": steps,
        "cost_spec": {k: v for k, v in spec.items()},
        "cost_analytic": J0,
        "cost_tuned": best_J,
        "evaluations": len(history),
        "optimizer_message": str(res.message),
        "scales": scales,
        "gains": gains,
        "metrics": metrics,
        "runtime_s": round(runtime, 1),
        "versions": _versions(),
    }


def summarize(data: Mapping[str, np.ndarray], spec: Mapping[str, Any], dt: float) -> dict[str, Any]:
    """Mean / worst episode metrics of a batched rollout for the task's error key."""
    n = data["valid"].shape[1]
    per = []
    for i in range(n):
        k = int(data["done_at"][i])
        per.append(episode_metrics(data[spec["error"]][:k, i], dt, spec["tol"], spec["t_check"]))
    out: dict[str, Any] = {}
    for key in per[0]:
        vals = np.array([p[key] for p in per])
        out[key] = {"mean": float(np.mean(vals)), "worst": float(np.max(vals))}
    early = (data["done_at"] < data["valid"].shape[0]) & data["terminated"]
    if spec.get("success") and "success" in data:
        s = data["success"].max(axis=0) > 0.5
        out["success_rate"] = float(np.mean(s))
        if s.any():
            t_done = data["done_at"][s] * dt
            out["completion_time"] = {"mean": float(np.mean(t_done)), "worst": float(np.max(t_done))}
        early &= ~s
    out["failures"] = int(np.sum(early | data["diverged"]))
    return out


def _versions() -> dict[str, str]:
    import numpy
    import scipy

    import sixdof

    v = {"sixdof": sixdof.__version__, "numpy": numpy.__version__, "scipy": scipy.__version__}
    try:
        import jax

        v["jax"] = jax.__version__
    except ImportError:  # pragma: no cover
        pass
    return v


def main(argv: list[str] | None = None) -> int:
    """The CLI; a user error (unknown env id, bad env kwargs) is one line on stderr and exit status 2."""
    from sixdof.baselines.train import run_cli

    return run_cli("python -m sixdof.baselines.tuning", lambda: _main(argv))


def _main(argv: list[str] | None) -> int:
    from sixdof.baselines.train import ENV_KWARGS_HELP, CLIError, OneLineParser, check_env_kwargs, parse_env_kwargs

    ap = OneLineParser(prog="python -m sixdof.baselines.tuning", description=__doc__.split("\n")[0])
    ap.add_argument("--env", required=True, help="env id, e.g. QuadHover-v0")
    ap.add_argument("--seed", type=int, default=0, help="episode seeds are 1000 seed + i")
    ap.add_argument("--episodes", type=int, default=8, help="seeded episodes per cost evaluation")
    ap.add_argument("--iters", type=int, default=60, help="maximum cost evaluations (Nelder-Mead maxfev)")
    ap.add_argument("--steps", type=int, default=None, help="steps per episode (default: the env's limit)")
    ap.add_argument("--kwargs", default=None, help="env kwargs as one JSON object, e.g. '{\"vehicle\": \"iris\"}'")
    ap.add_argument("--env-kwargs", nargs="*", default=[], metavar="KEY=VALUE", help=ENV_KWARGS_HELP)
    ap.add_argument("--groups", nargs="*", default=None, help="subset of the agent's SCALE_GROUPS to tune")
    ap.add_argument("--out", required=True, help="output JSON path")
    ap.add_argument("--quiet", action="store_true")
    a = ap.parse_args(argv)
    if a.env not in TASKS:
        raise CLIError(f"unknown env id {a.env!r}; known ids: {', '.join(TASKS)}")
    env_kwargs = parse_env_kwargs(([a.kwargs] if a.kwargs else []) + list(a.env_kwargs))
    check_env_kwargs(a.env, env_kwargs, exclude=("backend", "render_mode"))
    command = "python -m sixdof.baselines.tuning " + " ".join(
        shlex.quote(x) for x in (argv if argv is not None else sys.argv[1:]))
    result = tune(a.env, a.seed, a.episodes, a.iters, a.steps, env_kwargs, a.groups, verbose=not a.quiet,
                  command=command)
    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2, default=float) + "\n")
    print(f"wrote {out}: J {result['cost_analytic']:.4f} -> {result['cost_tuned']:.4f} "
          f"({result['evaluations']} evaluations, {result['runtime_s']} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())

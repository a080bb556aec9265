"""Benchmark PID and trained policies on the same seeded scenario suite; write Markdown/CSV tables and plots.

Usage::

    python -m sixdof.baselines.evaluate --env QuadHover-v0 AUVDepth-v0 --episodes 8 --out runs/benchmark
    python -m sixdof.baselines.evaluate --env QuadHover-v0 --policy runs/ppo/QuadHover-v0_s0/best_policy.zip \\
        --scenarios nominal wind --steps 300

``--env-kwargs KEY=VALUE ...`` has the syntax of ``train`` (:func:`sixdof.baselines.train.parse_env_kwargs`).
A user error (unknown env id, env kwarg, scenario, a missing or mismatched policy zip) is one line on stderr
and exit status 2.

Agents: the tuned PID of each env (:func:`sixdof.baselines.agent.make_pid`, unless ``--no-pid``) and the
trained policies given with ``--policy [ENV=]ZIP`` (a zip written by :func:`sixdof.baselines.train.save_policy`
knows its env id); without ``--policy`` the committed ``baselines/policies/*_<env id>.zip`` are used.

Protocol: per env and scenario (:mod:`sixdof.baselines.scenarios`) one native vector env runs ``--episodes``
episodes at once; sub-env k is reset with ``seed + k``, so every agent faces the same initial states,
disturbances and sensor noise. Each episode runs to its end (``max_episode_steps`` or ``--steps``).

Metrics per episode (:data:`sixdof.baselines.scenarios.ENV_METRICS` picks the error and tolerance):

* success: no failure (crash, flip, out of bounds, broach, too deep, divergence) and the error within
  the tolerance for the last ``success_window`` seconds (waypoint envs: the task's own ``success``);
* RMSE of the error magnitude over the episode (after a failure the last error is held to the end, so an
  early crash does not shorten the average); ``rmse_late``: the same over the second half;
* settling time: per target segment (a mid-episode target change starts a new one), the time after which
  the error stays within the tolerance up to the segment's end (censored at the segment end when it never
  settles), averaged over segments;
* overshoot [%]: per segment and tracked axis with an initial error above the tolerance,
  max(0, -sign(e0) e(t)) / |e0|, the largest over axes and segments;
* effort: mean of |a|^2 / n_a (normalised actions); energy [J]: ``info["energy"]`` at the end, else
  sum(power) dt; return: sum of rewards.

Outputs in ``--out``: ``results.md`` (mean +- std over episodes per env, scenario, agent), ``results.csv``
(the same, numeric), ``episodes.csv`` (every episode) and ``<env>_curves.png`` (episode ``seed`` of each
scenario: tracking and actuator curves of all agents on one figure, matplotlib Agg).
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import math
import sys
import time
import warnings
from pathlib import Path
from typing import Any, Mapping, Sequence, cast

import numpy as np

import sixdof  # noqa: F401  (registers the env ids)
from sixdof.baselines.scenarios import ENV_METRICS, Scenario, scenario_suite

__all__ = ["METRICS", "POLICIES_DIR", "EpisodeData", "run_episodes", "episode_metrics", "evaluate",
           "default_policies", "observation_kwargs", "policy_observation_kwargs", "write_csv", "write_tables",
           "plot_curves", "check_policy", "main"]

POLICIES_DIR = Path(__file__).resolve().parent / "policies"
#: env kwargs that change only what the policy observes (not the dynamics or any random draw): a policy trained
#: with them is evaluated on an env made with them, on the same seeded episodes as the other agents
OBSERVATION_KWARGS = ("observe_rotors",)


def observation_kwargs(env_kwargs: Mapping[str, Any] | None) -> dict[str, Any]:
    """The observation-only entries (:data:`OBSERVATION_KWARGS`) of a policy's training env kwargs."""
    return {k: v for k, v in (env_kwargs or {}).items() if k in OBSERVATION_KWARGS}


def policy_observation_kwargs(agent: Any) -> dict[str, Any]:
    """:func:`observation_kwargs` of an agent's ``meta["env_kwargs"]`` (empty for the PID)."""
    return observation_kwargs((getattr(agent, "meta", None) or {}).get("env_kwargs"))
#: (column, header, unit) of the summary tables, in order
METRICS: tuple[tuple[str, str, str], ...] = (
    ("success", "success", ""),
    ("rmse", "RMSE", "{unit}"),
    ("rmse_late", "RMSE 2nd half", "{unit}"),
    ("settling_time", "settling", "s"),
    ("overshoot", "overshoot", "%"),
    ("effort", "effort", ""),
    ("energy", "energy", "J"),
    ("return", "return", ""),
)


# --------------------------------------------------------------------------------------------------
# Rollouts
# --------------------------------------------------------------------------------------------------


@dataclasses.dataclass
class EpisodeData:
    """Recorded batch of episodes (T steps, n episodes); arrays after an episode's end are masked by ``valid``."""

    dt: float
    seeds: list[int]
    action: np.ndarray  # (T, n, a)
    reward: np.ndarray  # (T, n)
    error: np.ndarray  # (T, n) error magnitude (info[error_key], absolute)
    signed: np.ndarray  # (T, n, k) signed tracked errors (position - target on the axes, or the scalar error)
    position: np.ndarray  # (T, n, 3)
    target: np.ndarray  # (T, n, 3)
    power: np.ndarray | None  # (T, n)
    energy: np.ndarray | None  # (T, n)
    success_flag: np.ndarray | None  # (T, n)
    valid: np.ndarray  # (T, n) bool
    done_at: np.ndarray  # (n,) steps until the episode ended (or T)
    failed: np.ndarray  # (n,) bool: failure termination or divergence


def _env_metrics(env_id: str) -> dict[str, Any]:
    if env_id in ENV_METRICS:
        return dict(ENV_METRICS[env_id])
    return dict(axes=(0, 1, 2), error_key="position_error", tol=0.1, success_window=1.0, unit="m")


def _render_fn(venv: Any):
    import jax

    task = venv.unwrapped.task

    def one(st: Any):
        d = task.render_data(st.task, st.params)
        return d["position"], d["target"]

    return jax.jit(jax.vmap(one))


def run_episodes(venv: Any, agent: Any, env_id: str, seed: int, steps: int, params: Any = None,
                 render_fn: Any = None) -> EpisodeData:
    """Run ``venv.num_envs`` episodes of ``agent`` (batched ``act(obs)``, ``reset()``) on a native vector env
    reset with ``seed`` (sub-env k: ``seed + k``) and, if given, ``options={"params": params}``."""
    spec = _env_metrics(env_id)
    n = venv.num_envs
    options = {"params": params} if params is not None else None
    obs, _ = venv.reset(seed=int(seed), options=options)
    if hasattr(agent, "reset"):
        agent.reset()
    render_fn = render_fn or _render_fn(venv)
    alive = np.ones(n, dtype=bool)
    done_at = np.full(n, steps)
    failed = np.zeros(n, dtype=bool)
    rec: dict[str, list] = {k: [] for k in ("action", "reward", "error", "position", "target", "valid",
                                            "power", "energy", "success")}
    for t in range(int(steps)):
        a = np.asarray(agent.act(obs), dtype=np.float32).reshape(n, -1)
        obs, r, term, trunc, info = venv.step(a)
        pos, tgt = (np.asarray(x, dtype=np.float64) for x in render_fn(venv.unwrapped.state))
        rec["valid"].append(alive.copy())
        rec["action"].append(a.astype(np.float64))
        rec["reward"].append(np.asarray(r, dtype=np.float64))
        rec["error"].append(np.abs(np.asarray(info[spec["error_key"]], dtype=np.float64)))
        rec["position"].append(pos)
        rec["target"].append(tgt)
        for k in ("power", "energy", "success"):
            if k in info:
                rec[k].append(np.asarray(info[k], dtype=np.float64))
        ended = alive & (np.asarray(term) | np.asarray(trunc))
        if ended.any():
            done_at[ended] = t + 1
            div = np.asarray(info.get("diverged", np.zeros(n, bool)), dtype=bool)
            succ = np.asarray(info.get("success", np.zeros(n)), dtype=np.float64) > 0.5
            failed |= ended & ((np.asarray(term, dtype=bool) & ~succ) | div)
            alive &= ~ended
        if not alive.any():
            break
    arr: dict[str, Any] = {k: np.asarray(v) if v else None for k, v in rec.items()}
    error, pos, tgt = arr["error"], arr["position"], arr["target"]
    axes = tuple(spec["axes"])
    if axes:
        signed = (pos - tgt)[:, :, list(axes)]
    else:
        key = spec["error_key"]
        signed = error[:, :, None]  # magnitude only (no signed component available)
        del key
    return EpisodeData(dt=float(venv.unwrapped.params.dt), seeds=[int(seed) + k for k in range(n)], action=arr["action"],
                       reward=arr["reward"], error=error, signed=signed, position=pos, target=tgt, power=arr["power"],
                       energy=arr["energy"], success_flag=arr["success"], valid=arr["valid"], done_at=done_at,
                       failed=failed)


# --------------------------------------------------------------------------------------------------
# Metrics
# --------------------------------------------------------------------------------------------------


def _segments(target: np.ndarray, T: int, axes: tuple[int, ...]) -> list[tuple[int, int]]:
    """Index ranges of constant target on the tracked ``axes`` (a jump > 1 mm starts a new segment; no axes:
    one segment). Only the tracked axes count: e.g. AUVDepth's target is (x, y of the vehicle, target depth)."""
    if not axes:
        return [(0, T)] if T > 0 else []
    tg = target[:T][:, list(axes)]
    jumps = np.nonzero(np.linalg.norm(np.diff(tg, axis=0), axis=-1) > 1e-3)[0] + 1
    bounds = [0, *jumps.tolist(), T]
    return [(a, b) for a, b in zip(bounds[:-1], bounds[1:]) if b > a]


def episode_metrics(data: EpisodeData, i: int, env_id: str, steps: int) -> dict[str, float]:
    """Metrics of episode ``i`` of ``data`` (see the module docstring)."""
    spec = _env_metrics(env_id)
    tol, dt = float(spec["tol"]), data.dt
    T = int(data.done_at[i])
    err = data.error[:T, i]
    # hold the last error to the nominal length after a failure
    full = np.concatenate([err, np.full(max(steps - T, 0), err[-1] if T else np.nan)]) if data.failed[i] else err
    half = full[len(full) // 2:]
    a = data.action[:T, i]
    segs = _segments(data.target[:, i], T, tuple(spec["axes"]))
    settle, over = [], []
    for s0, s1 in segs:
        e = err[s0:s1]
        above = np.nonzero(e > tol)[0]
        settle.append(0.0 if above.size == 0 else (above[-1] + 1) * dt)
        sg = data.signed[s0:s1, i, :]
        e0 = sg[0]
        for k in range(sg.shape[1]):
            if abs(e0[k]) > tol and spec["axes"]:
                over.append(max(0.0, float(np.max(-np.sign(e0[k]) * sg[:, k]))) / abs(e0[k]) * 100.0)
    if data.success_flag is not None and spec.get("success_key"):
        success = bool(np.max(data.success_flag[:T, i]) > 0.5)
    else:
        w = max(int(round(float(spec["success_window"]) / dt)), 1)
        success = (not data.failed[i]) and T >= min(steps, len(data.valid)) and bool(np.all(err[-w:] <= tol))
    if data.energy is not None:
        energy = float(data.energy[T - 1, i])
    elif data.power is not None:
        energy = float(np.sum(data.power[:T, i]) * dt)
    else:
        energy = math.nan
    return {
        "success": float(success),
        "failed": float(data.failed[i]),
        "steps": float(T),
        "rmse": float(np.sqrt(np.mean(full**2))),
        "rmse_late": float(np.sqrt(np.mean(half**2))),
        "settling_time": float(np.mean(settle)) if settle else math.nan,
        "overshoot": float(np.max(over)) if over else 0.0,
        "effort": float(np.mean(np.sum(a * a, axis=-1) / a.shape[-1])) if T else math.nan,
        "energy": energy,
        "return": float(np.sum(data.reward[:T, i])),
    }


# --------------------------------------------------------------------------------------------------
# Agents
# --------------------------------------------------------------------------------------------------


def default_policies(env_id: str, directory: str | Path = POLICIES_DIR) -> list[Path]:
    """Committed policies for ``env_id``: ``<directory>/*_<env id>.zip``."""
    return sorted(Path(directory).glob(f"*_{env_id}.zip"))


def _load_learned(path: str | Path) -> Any:
    from sixdof.baselines.train import load_policy

    pol = load_policy(path)
    if not pol.meta.get("algo"):
        pol.name = Path(path).stem
    return pol


def _make_pid(env: Any) -> Any:
    from sixdof.baselines.agent import make_pid

    agent = make_pid(env)
    agent.name = "PID"
    return agent


# --------------------------------------------------------------------------------------------------
# Benchmark
# --------------------------------------------------------------------------------------------------


def evaluate(
    env_ids: Sequence[str],
    policies: Mapping[str, Sequence[str | Path]] | None = None,
    pid: bool = True,
    episodes: int = 5,
    seed: int = 0,
    scenarios: Sequence[str] | None = None,
    steps: int | None = None,
    out: str | Path = "runs/benchmark",
    plots: bool = True,
    env_kwargs: Mapping[str, Any] | None = None,
    verbose: bool = True,
) -> dict[str, Any]:
    """Run the benchmark and write the tables (and plots); returns {"summary": rows, "episodes": rows, "files": [...]}.

    ``policies`` maps an env id to policy zips (default: :func:`default_policies`); ``scenarios`` selects
    scenario names (default: each env's whole suite; names an env lacks are skipped); ``steps`` caps the
    episode length (default: the env's ``max_episode_steps``).
    """
    import gymnasium as gym

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    ep_rows: list[dict[str, Any]] = []
    sum_rows: list[dict[str, Any]] = []
    curves: dict[str, list] = {}
    t_start = time.perf_counter()
    for env_id in env_ids:
        spec = gym.spec(env_id)
        n_steps = int(steps if steps is not None else (spec.max_episode_steps or 1000))
        suite = scenario_suite(env_id)
        if scenarios is not None:
            suite = [s for s in suite if s.name in scenarios]
        paths = list((policies or {}).get(env_id, default_policies(env_id)))
        agents: list[Any] = []
        nominal_env = gym.make(env_id, **dict(env_kwargs or {}))
        if pid:
            try:
                agents.append(_make_pid(nominal_env))
            except (ImportError, ValueError, AttributeError) as exc:
                warnings.warn(f"{env_id}: no PID baseline ({exc}); benchmarking the learned policies only", stacklevel=2)
        for p in paths:
            pol = _load_learned(p)
            if pol.env_id not in (None, env_id):
                warnings.warn(f"{p} was trained on {pol.env_id}, evaluated on {env_id}", stacklevel=2)
            obs_kw = policy_observation_kwargs(pol)
            obs_env = gym.make(env_id, **{**dict(env_kwargs or {}), **obs_kw}) if obs_kw else nominal_env
            want = cast(tuple[int, ...], obs_env.observation_space.shape)  # a Box: never None
            if obs_env is not nominal_env:
                obs_env.close()
            have = tuple(pol.observation_shape)
            if tuple(want) != tuple(have):
                raise ValueError(f"{p}: policy observation shape {have} != {env_id}'s {want}")
            agents.append(pol)
        nominal_env.close()
        names = [getattr(a, "name", type(a).__name__) for a in agents]
        # make repeated names unique: "<algo> s<training seed>", else "<algo>#k" (unique names stay)
        for k, a in enumerate(agents):
            if names.count(names[k]) > 1:
                seed_k = getattr(a, "meta", {}).get("seed")
                a.name = f"{names[k]} s{seed_k}" if seed_k is not None else f"{names[k]}#{k}"
        named = [a.name for a in agents]
        for k, a in enumerate(agents):
            if named.count(named[k]) > 1:
                a.name = f"{names[k]}#{k}"
        venvs: dict[str, Any] = {}
        curves[env_id] = []
        for sc in suite:
            sc_curves = {}
            for agent in agents:
                # a policy's observation-only training kwargs: same dynamics and draws, its own observation
                kw = {**dict(env_kwargs or {}), **dict(sc.env_kwargs), **policy_observation_kwargs(agent)}
                key = json.dumps(kw, sort_keys=True, default=repr)
                if key not in venvs:
                    venv = gym.make_vec(env_id, num_envs=int(episodes), max_episode_steps=n_steps, **kw)
                    venvs[key] = (venv, _render_fn(venv), cast(Any, venv.unwrapped).params)
                venv, render_fn, nominal = venvs[key]
                params = sc.params(nominal)
                params = nominal if params is None else params
                t0 = time.perf_counter()
                data = run_episodes(venv, agent, env_id, seed, n_steps, params=params, render_fn=render_fn)
                rows = []
                for i in range(venv.num_envs):
                    m = episode_metrics(data, i, env_id, n_steps)
                    rows.append(m)
                    ep_rows.append({"env": env_id, "scenario": sc.name, "agent": agent.name, "seed": data.seeds[i], **m})
                summary: dict[str, Any] = {"env": env_id, "scenario": sc.name, "agent": agent.name,
                                           "episodes": len(rows)}
                for metric in rows[0]:
                    vals = np.asarray([r[metric] for r in rows], dtype=np.float64)
                    summary[metric] = float(np.nanmean(vals)) if np.isfinite(vals).any() else math.nan
                    summary[metric + "_std"] = float(np.nanstd(vals)) if np.isfinite(vals).any() else math.nan
                sum_rows.append(summary)
                sc_curves[agent.name] = data
                if verbose:
                    print(f"{env_id:18s} {sc.name:14s} {agent.name:10s} success {summary['success']:.2f} "
                          f"rmse {summary['rmse']:.4f}+-{summary['rmse_std']:.4f} return {summary['return']:8.1f} "
                          f"({time.perf_counter() - t0:.1f} s)", flush=True)
            curves[env_id].append((sc, sc_curves))
        for venv, _, _ in venvs.values():
            venv.close()
    files = write_tables(sum_rows, ep_rows, out, {
        "episodes": episodes, "seed": seed, "steps": steps, "wall_time_s": time.perf_counter() - t_start})
    if plots:
        for env_id, items in curves.items():
            if items and items[0][1]:
                files.append(plot_curves(env_id, items, out / f"{env_id}_curves.png"))
    return {"summary": sum_rows, "episodes": ep_rows, "files": files}


def _fmt(mean: float, std: float, key: str) -> str:
    if not np.isfinite(mean):
        return "n/a"
    if key == "success":
        return f"{100 * mean:.0f} %"
    digits = {"rmse": 3, "rmse_late": 3, "settling_time": 2, "overshoot": 1, "effort": 3, "energy": 2, "return": 1}[key]
    return f"{mean:.{digits}f} ± {std:.{digits}f}"


def write_csv(path: str | Path, rows: Sequence[Mapping[str, Any]]) -> Path:
    """Write dict rows as CSV (columns: every key, in first-seen order; missing cells empty)."""
    keys: list[str] = []
    for r in rows:
        keys += [k for k in r if k not in keys]
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=keys)
        w.writeheader()
        w.writerows(rows)
    return Path(path)


def write_tables(summary: Sequence[Mapping[str, Any]], episodes: Sequence[Mapping[str, Any]], out: str | Path,
                 settings: Mapping[str, Any] | None = None) -> list[Path]:
    """Write ``results.md``, ``results.csv`` and ``episodes.csv`` to ``out``; returns their paths."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    files = []
    for name, rows in (("results.csv", summary), ("episodes.csv", episodes)):
        files.append(write_csv(out / name, rows))
    lines = ["# sixdof benchmark: PID vs learned policies", ""]
    if settings:
        lines += ["Settings: " + ", ".join(f"{k} = {v if not isinstance(v, float) else round(v, 1)}"
                                         for k, v in settings.items()), ""]
    lines += ["Mean ± std over the episodes (seeds `seed + k`, the same for every agent). Success: no failure and "
              "the error within the tolerance at the end; RMSE of the tracking-error magnitude (held after a "
              "failure); settling time censored at the segment end; effort = mean |a|²/n_a.", ""]
    by_seed = {(e["env"], e["scenario"], e["agent"], e["seed"]): e for e in episodes}
    for env_id in dict.fromkeys(r["env"] for r in summary):
        spec = _env_metrics(env_id)
        unit = spec["unit"]
        lines += [f"## {env_id}", "", f"Error: `{spec['error_key']}` [{unit}], tolerance {spec['tol']} {unit}.", ""]
        heads = ["scenario", "agent"] + [h + (f" [{u.format(unit=unit)}]" if u else "") for _, h, u in METRICS]
        lines += ["| " + " | ".join(heads) + " |", "|" + "---|" * len(heads)]
        rows = [r for r in summary if r["env"] == env_id]
        for r in rows:
            cells = [r["scenario"], r["agent"]] + [_fmt(r[k], r.get(k + "_std", math.nan), k) for k, _, _ in METRICS]
            lines.append("| " + " | ".join(cells) + " |")
        lines.append("")
        # learned vs PID on RMSE
        pid = {r["scenario"]: r for r in rows if r["agent"] == "PID"}
        learned = [r for r in rows if r["agent"] != "PID"]
        if pid and learned:
            lines.append("Learned vs PID (RMSE ratio of the means < 1: the learned policy tracks better; paired: "
                         "episodes with the same seed in which its RMSE is lower):")
            lines.append("")
            for r in learned:
                p = pid.get(r["scenario"])
                if p and p["rmse"] > 0:
                    maybe = [(e, by_seed.get((env_id, r["scenario"], "PID", e["seed"]))) for e in episodes
                             if (e["env"], e["scenario"], e["agent"]) == (env_id, r["scenario"], r["agent"])]
                    pairs = [(e, q) for e, q in maybe if q is not None]
                    wins = sum(e["rmse"] < q["rmse"] for e, q in pairs)
                    lines.append(f"- {r['scenario']}: {r['agent']} / PID = {r['rmse'] / p['rmse']:.2f}, lower RMSE in "
                                 f"{wins}/{len(pairs)} episodes (success {100 * r['success']:.0f} % vs "
                                 f"{100 * p['success']:.0f} %)")
            lines.append("")
    lines += seed_table(summary)
    path = out / "results.md"
    path.write_text("\n".join(lines))
    files.append(path)
    return files


def agent_group(name: str) -> str:
    """The policy family of an agent name: "PPO-JAX s2" and "PPO-JAX#3" -> "PPO-JAX" (training seeds pooled)."""
    import re

    return re.sub(r"( s\d+|#\d+)$", "", name)


def seed_table(summary: Sequence[Mapping[str, Any]]) -> list[str]:
    """Markdown lines: per env and scenario, the PID and each policy family over its training seeds (mean ± std
    of the per-policy mean RMSE, success and effort), with the RMSE ratio to the PID. Families with one policy
    are listed too (std n/a)."""
    lines: list[str] = []
    for env_id in dict.fromkeys(r["env"] for r in summary):
        rows = [r for r in summary if r["env"] == env_id]
        groups = list(dict.fromkeys(agent_group(r["agent"]) for r in rows if r["agent"] != "PID"))
        if not groups:
            continue
        unit = _env_metrics(env_id)["unit"]
        lines += [f"### {env_id}: PID vs learned over training seeds", "",
                  "| scenario | PID RMSE [" + unit + "] | " + " | ".join(
                      f"{g} RMSE (n seeds) | {g} / PID | {g} success | {g} effort" for g in groups) + " |",
                  "|" + "---|" * (2 + 4 * len(groups))]
        for scen in dict.fromkeys(r["scenario"] for r in rows):
            pid = [r for r in rows if r["scenario"] == scen and r["agent"] == "PID"]
            p = pid[0]["rmse"] if pid else math.nan
            cells = [scen, f"{p:.3f}" if np.isfinite(p) else "n/a"]
            for g in groups:
                mem = [r for r in rows if r["scenario"] == scen and r["agent"] != "PID" and agent_group(r["agent"]) == g]
                v = np.asarray([r["rmse"] for r in mem], dtype=np.float64)
                sd = f"{np.std(v):.3f}" if len(v) > 1 else "n/a"
                cells += [f"{np.mean(v):.3f} ± {sd} ({len(v)})", f"{np.mean(v) / p:.2f}" if p > 0 else "n/a",
                          f"{100 * np.mean([r['success'] for r in mem]):.0f} %",
                          f"{np.mean([r['effort'] for r in mem]):.3f}"]
            lines.append("| " + " | ".join(cells) + " |")
        lines.append("")
    return lines


def plot_curves(env_id: str, items: Sequence[tuple[Scenario, Mapping[str, EpisodeData]]], path: str | Path,
                episode: int = 0) -> Path:
    """One figure per env: per scenario (rows) the tracking curve and the actuator commands of every agent
    (episode ``episode`` of each batch, i.e. seed ``seed + episode``)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    spec = _env_metrics(env_id)
    axes_idx = tuple(spec["axes"])
    n = len(items)
    fig, axs = plt.subplots(n, 2, figsize=(12, 2.4 * n), squeeze=False, sharex="col")
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for row, (sc, runs) in enumerate(items):
        ax_e, ax_a = axs[row]
        for c, (name, d) in enumerate(runs.items()):
            T = int(d.done_at[episode])
            t = np.arange(1, T + 1) * d.dt
            col = colors[c % len(colors)]
            if len(axes_idx) == 1:
                k = axes_idx[0]
                ax_e.plot(t, d.position[:T, episode, k], color=col, label=name)
                ax_e.plot(t, d.target[:T, episode, k], color=col, ls="--", lw=0.8)
                ax_e.set_ylabel(f"axis {k} [{spec['unit']}]\n(-- target)", fontsize=8)
            else:
                ax_e.plot(t, d.error[:T, episode], color=col, label=name)
                ax_e.set_ylabel(f"|error| [{spec['unit']}]", fontsize=8)
            for j in range(d.action.shape[-1]):
                ax_a.plot(t, d.action[:T, episode, j], color=col, lw=0.8, alpha=0.9 if j == 0 else 0.5,
                          label=name if j == 0 else None)
            if d.failed[episode]:
                ax_e.axvline(t[-1], color=col, ls=":", lw=1)
        ax_e.set_title(f"{sc.name}: {sc.description}", fontsize=8, loc="left")
        ax_a.set_ylabel("action", fontsize=8)
        ax_a.set_ylim(-1.05, 1.05)
        if spec["tol"] and len(axes_idx) != 1:
            ax_e.axhline(spec["tol"], color="k", lw=0.5, ls=":")
        if row == 0:
            ax_e.legend(fontsize=7, loc="upper right")
            ax_a.legend(fontsize=7, loc="upper right")
    axs[-1, 0].set_xlabel("t [s]")
    axs[-1, 1].set_xlabel("t [s]")
    fig.suptitle(f"{env_id}: tracking (left) and actuator commands (right), seed episode {episode}", fontsize=10)
    fig.tight_layout(rect=(0, 0, 1, 1 - 0.35 / (2.4 * n)))
    path = Path(path)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


# --------------------------------------------------------------------------------------------------
# CLI
# --------------------------------------------------------------------------------------------------


def _parser() -> argparse.ArgumentParser:
    from sixdof.baselines.train import ENV_KWARGS_HELP, OneLineParser, known_env_ids

    p = OneLineParser(prog="python -m sixdof.baselines.evaluate", description=__doc__.split("\n\n")[0],
                      epilog="env ids: " + ", ".join(known_env_ids()))
    p.add_argument("--env", nargs="+", default=["QuadHover-v0", "AUVDepth-v0"])
    p.add_argument("--policy", nargs="*", default=None, metavar="[ENV=]ZIP",
                   help="trained policies (default: baselines/policies/*_<env>.zip); ENV= if the zip has no metadata")
    p.add_argument("--no-pid", action="store_true")
    p.add_argument("--episodes", type=int, default=5, help="episodes (seeds) per scenario and agent")
    p.add_argument("--seed", type=int, default=0, help="first seed (episode k: seed + k)")
    p.add_argument("--scenarios", nargs="*", default=None, help="scenario names (default: the whole suite)")
    p.add_argument("--steps", type=int, default=None, help="episode length cap (default: max_episode_steps)")
    p.add_argument("--out", default="runs/benchmark")
    p.add_argument("--no-plots", action="store_true")
    p.add_argument("--env-kwargs", nargs="*", default=[], metavar="KEY=VALUE",
                   help="for every scenario (under the scenario's own kwargs): " + ENV_KWARGS_HELP)
    return p


def check_policy(path: str | Path, env_id: str | None = None) -> Any:
    """Load a policy zip for a CLI: a missing or unreadable file, or one whose observation shape does not fit
    ``env_id``, raises :class:`~sixdof.baselines.train.CLIError`. Returns the loaded policy."""
    import zipfile

    import gymnasium as gym

    from sixdof.baselines.train import CLIError, load_policy

    p = Path(path)
    if not p.is_file():
        raise CLIError(f"--policy {path}: no such file")
    try:
        pol = load_policy(p)
    except (zipfile.BadZipFile, KeyError, ValueError, OSError, json.JSONDecodeError) as exc:
        raise CLIError(f"--policy {path}: not a policy zip written by sixdof.baselines.train ({exc})") from None
    if env_id is not None:
        env = gym.make(env_id, backend="numpy", **policy_observation_kwargs(pol))
        want = tuple(cast(tuple[int, ...], env.observation_space.shape))  # a Box: never None
        env.close()
        have = tuple(pol.observation_shape)
        if want != have:
            trained = f" (trained on {pol.env_id})" if pol.env_id else ""
            raise CLIError(f"--policy {path}: observation shape {have}{trained} does not fit {env_id}'s {want}")
    return pol


def _main(argv: list[str]) -> dict[str, Any]:
    from sixdof.baselines.train import CLIError, check_env_id, check_env_kwargs, parse_env_kwargs

    args = _parser().parse_args(argv)
    for env_id in args.env:
        check_env_id(env_id)
    env_kwargs = parse_env_kwargs(args.env_kwargs)
    for env_id in args.env:
        check_env_kwargs(env_id, env_kwargs, exclude=("backend", "render_mode"))  # the native JAX vector env
    if args.scenarios is not None:
        known = {s.name for env_id in args.env for s in scenario_suite(env_id)}
        bad = [s for s in args.scenarios if s not in known]
        if bad:
            raise CLIError(f"--scenarios: unknown {bad[0]!r} for {', '.join(args.env)}; known: {', '.join(sorted(known))}")
    if args.episodes < 1:
        raise CLIError(f"--episodes must be >= 1, got {args.episodes}")
    policies: dict[str, list[str]] | None = None
    if args.policy is not None:
        policies = {e: [] for e in args.env}
        for item in args.policy:
            env_id, sep, path = item.partition("=")
            if sep and env_id not in args.env:
                check_env_id(env_id)
            pol = check_policy(path if sep else item, env_id if sep else None)
            if not sep:
                path, env_id = item, pol.env_id
                if env_id is None:
                    raise CLIError(f"--policy {item}: the policy has no env id; pass ENV=ZIP")
                if env_id not in args.env:
                    raise CLIError(f"--policy {item} was trained on {env_id}, which is not in --env {' '.join(args.env)}")
                check_policy(path, env_id)
            policies.setdefault(env_id, []).append(path)
    res = evaluate(args.env, policies, pid=not args.no_pid, episodes=args.episodes, seed=args.seed,
                   scenarios=args.scenarios, steps=args.steps, out=args.out, plots=not args.no_plots,
                   env_kwargs=env_kwargs or None)
    for f in res["files"]:
        print(f"wrote {f}")
    return res


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    """The CLI (see the module docstring); a user error is one line on stderr and exit status 2."""
    from sixdof.baselines.train import run_cli

    argv = list(sys.argv[1:] if argv is None else argv)
    return run_cli("python -m sixdof.baselines.evaluate", lambda: _main(argv))


if __name__ == "__main__":
    main()

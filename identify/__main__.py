"""Command line: calibrate on known-good logs, then diagnose other logs against that calibration.

    python -m sixdof.identify --vehicle crazyflie --baseline NORMAL_LOGS... [--] LOGS_TO_DIAGNOSE... --out DIR

Baseline and diagnosed logs: every path after ``--baseline`` up to ``--`` (or up to the first path in a
different directory than the first baseline path, when no ``--`` is given) is a baseline log; the rest are
diagnosed. ``--baseline`` may also be repeated, take a directory (all logs in it) or a quoted glob, and
``--calibration FILE`` replaces the baseline with a saved calibrated.json. ``--loo`` also diagnoses every
baseline log against a calibration on the others (controls: the false-alarm baseline of known-good flights).

Writes ``DIR/calibrated.json`` (load it with ``sixdof.identify.load``), ``DIR/calibration/report.{json,md}``,
and per diagnosed log ``DIR/<log name>/report.{json,md}`` with figures; with exactly one diagnosed log
``DIR/report.json`` is that log's report, with several it is a summary of all. Progress goes to stderr.
Exit status: 0 on success; 2 when an input is unusable (one line per unusable file on stderr, the usable
ones are still processed), when no baseline log is usable, or on bad arguments; 3 when the calibration fails
the goodness-of-fit gate (unless ``--force``).

Goodness-of-fit gate: after calibrating, every channel's held-out NRMSE (report.json ``error_after``; RMSE
over the std of the measured channel, so 1 is no better than predicting the mean) must be at most
``--max-nrmse`` (default per vehicle, :data:`sixdof.identify.report.MAX_NRMSE`: 1.25 for the quads, whose
real calibrations (CrazyPAD E9, PX4) leave at most 1.15 in the thrust-pattern channels that carry little
explainable variance, against 1.33 for a log whose motor commands do not belong to its motion; 1.5 marine).
Otherwise "model cannot explain the baseline: <worst channels>; <residual evidence>" goes to stderr and the
top of calibration/report.md, the calibration is written to calibration/calibrated_rejected.json instead of
calibrated.json, no log is diagnosed (they are listed as not diagnosed) and the exit status is 3;
``--force`` diagnoses anyway (the message stays in every report).

An effect whose fitted parameter sits at one of its bounds is not a finding: the loop rejects it
(:class:`sixdof.identify.loop.LoopConfig` ``reject_at_bound``) and says so on stderr and in report.md
("<effect>: <param> at its bound <value>; not reported as a finding").

The last lines for each diagnosed log (and the top of its report.md) are a plain verdict built from the
report (:func:`sixdof.identify.report.verdict`) with its caveats.

Flight-to-flight variation (quads): with >= 3 baseline logs the calibration measures how much every candidate
effect varies between the known-good flights, with each flight's own mass change fitted as a per-flight
nuisance (payload, battery mass and state: :func:`sixdof.identify.calibrated.default_nuisance`); a diagnosed
change is a finding only beyond ``3`` standard errors of that spread (report: ``confidence`` per effect, the
nuisance's shift under ``nuisance``). ``--pool`` also diagnoses the logs of each directory together (the
CrazyPAD layout: one directory per condition): one pooled report per directory with >= 2 usable logs in
``DIR/pooled__<directory name>/report.{json,md}``, the per-flight mass fitted per log and the shared change
tested against the spread's standard error over that many flights (std sqrt(1/n + 1/n_baseline)), so a
shift that is consistent over the flights but below 3 sigma in each becomes a finding with its confidence;
its verdict line comes after the per-log ones. Effect selection: the greedy add-best-effect loop, then a
search over every set of up to three of the best-screened effects (``selection_search`` in report.json; the
verdict says when the two disagree).

Marine fit (``--fit``): ``simulation`` (default; :mod:`sixdof.identify.marine_sim_model`) simulates every 5 s
window of a log from its measured start with the vehicle's step and compares body velocity, rates, roll, pitch
and depth; the calibration fits the structural coefficients first (fin pairs, propeller, hull lift, Munk
moment, damping, added mass, delay). ``equation`` fits the body acceleration of the derivative to the
differentiated measured velocity. A ``--calibration`` file brings its own.

Vehicles: ``crazyflie`` (CrazyPAD / Bitcraze uSD motor logs), ``px4`` (ULog multirotor), ``quad`` (full-state
quadcopter logs, Crazyflie 2.x nominal, CSV/Parquet with the columns of
:data:`sixdof.identify.quad_logs.QUAD_STATE_COLUMNS`: x..qz, vx..vz ENU, p, q, r FLU, w1..w4 rad/s, vbat V;
write them with :func:`sixdof.identify.quad_logs.quad_log` + :func:`sixdof.identify.csvlog.write_csv_log`),
``auv`` (REMUS 100)
and ``rov`` (BlueROV2 Heavy) from CSV/Parquet logs in the project schema with the columns of
:data:`sixdof.identify.marine_logs.MARINE_STATE_COLUMNS` (13-state, NED/FRD) and
:func:`sixdof.identify.marine_logs.marine_control_columns` (write them with
:func:`sixdof.identify.marine_logs.marine_log` + :func:`sixdof.identify.csvlog.write_csv_log`).
"""

from __future__ import annotations

import argparse
import dataclasses
import glob
import json
import sys
import time
from pathlib import Path
from typing import Any

VEHICLES = ("crazyflie", "px4", "quad", "auv", "rov")
USAGE = ("python -m sixdof.identify --vehicle {crazyflie,px4,quad,auv,rov} --out DIR\n"
         "       (--baseline LOG [LOG ...] | --calibration FILE) [--] [LOG_TO_DIAGNOSE ...]\n"
         "       [--fit {simulation,equation}] [--max-nrmse X] [--force] [--loo] [--max-effects N] [--folds K] [--min-improvement F]\n"
         "       [--pool] [--no-plots] [--quiet] [--verbose]")
#: goodness-of-fit gate defaults (see sixdof.identify.report.MAX_NRMSE)
from sixdof.identify.report import MAX_NRMSE  # noqa: E402
_LOG_EXT = (".bin", ".ulg", ".ulog", ".csv", ".parquet")


class _Progress:
    def __init__(self, quiet: bool):
        self.quiet = quiet
        self.t0 = time.perf_counter()

    def __call__(self, msg: str) -> None:
        if not self.quiet:
            sys.stderr.write(f"[{time.perf_counter() - self.t0:7.1f} s] {msg}\n")
            sys.stderr.flush()


def _expand(token: str) -> list[str]:
    p = Path(token)
    if p.is_dir():
        return sorted(str(q) for q in p.iterdir() if q.suffix.lower() in _LOG_EXT)
    if any(ch in token for ch in "*?["):
        return sorted(glob.glob(token))
    return [token]


def split_logs(argv: list[str]) -> tuple[list[str], list[str], list[str]]:
    """(baseline, diagnose, remaining argv) from the raw argument list (see the module docstring)."""
    baseline: list[str] = []
    diagnose: list[str] = []
    rest: list[str] = []
    i = 0
    explicit_sep = False
    while i < len(argv):
        a = argv[i]
        if a == "--baseline":
            i += 1
            group = []
            while i < len(argv) and not argv[i].startswith("-"):
                group.append(argv[i])
                i += 1
            if i < len(argv) and argv[i] == "--":
                explicit_sep = True
                i += 1
                while i < len(argv) and not argv[i].startswith("--"):
                    diagnose.append(argv[i])
                    i += 1
                baseline += group
            else:
                if not group:
                    raise SystemExit("error: --baseline needs at least one log")
                first_dir = str(Path(group[0]).parent) if not Path(group[0]).is_dir() else group[0]
                k = 1
                while k < len(group) and str(Path(group[k]).parent) == first_dir and not Path(group[k]).is_dir():
                    k += 1
                baseline += group[:k]
                diagnose += group[k:]
            continue
        if a.startswith("--baseline="):
            baseline.append(a.split("=", 1)[1])
            i += 1
            continue
        if a == "--":
            i += 1
            continue
        if a.startswith("-"):
            rest.append(a)
            if "=" not in a and i + 1 < len(argv) and a in ("--vehicle", "--out", "--calibration", "--max-effects",
                                                            "--folds", "--min-improvement", "--max-nrmse"):
                rest.append(argv[i + 1])
                i += 2
                continue
            i += 1
            continue
        diagnose.append(a)
        i += 1
    del explicit_sep
    b = [x for t in baseline for x in _expand(t)]
    d = [x for t in diagnose for x in _expand(t)]
    return b, d, rest


def _prepare(vehicle: str, path: str, progress: _Progress, fit: str = "simulation"):
    """(ModelData, model or None) for one log, or raise ValueError with a one-line reason; marine logs as
    simulation windows (``fit`` "simulation") or for the equation-error model ("equation")."""
    from sixdof.identify.quad_logs import crazyflie_data, px4_data, px4_model
    from sixdof.identify.logs import load_log

    log = load_log(path)
    if vehicle == "crazyflie":
        return crazyflie_data(log), None
    if vehicle == "quad":
        from sixdof.identify.quad_logs import quad_log_data

        return quad_log_data(log), None
    if vehicle in ("auv", "rov"):
        from sixdof.identify.marine_logs import marine_log_data

        md = marine_log_data(log, vehicle)
        if fit == "simulation":
            from sixdof.identify.marine_sim_model import sim_data_from

            md = sim_data_from(md)
        return md, None
    model = px4_model(log)
    return px4_data(log, model=model), model


def _one_line(exc: BaseException) -> str:
    s = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
    return s if len(s) < 400 else s[:397] + "..."


def main(argv: list[str] | None = None) -> int:
    raw = list(sys.argv[1:] if argv is None else argv)
    try:
        baseline, diagnose_logs, rest = split_logs(raw)
    except SystemExit as exc:
        sys.stderr.write(f"{exc}\n")
        return 2
    ap = argparse.ArgumentParser(prog="python -m sixdof.identify", description=__doc__.split("\n\n")[0],
                                 usage=USAGE, formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__)
    ap.add_argument("--vehicle", required=True, choices=VEHICLES)
    ap.add_argument("--out", required=True, help="output directory")
    ap.add_argument("--calibration", help="use this calibrated.json instead of calibrating on --baseline")
    ap.add_argument("--fit", choices=("simulation", "equation"), default="simulation",
                    help="marine vehicles: simulation error over 5 s windows (default) or equation error on the "
                         "differentiated velocity; a --calibration file brings its own")
    ap.add_argument("--max-effects", type=int, default=5)
    ap.add_argument("--folds", type=int, default=4)
    ap.add_argument("--min-improvement", type=float, default=0.02, help="relative held-out cost reduction")
    ap.add_argument("--loo", action="store_true",
                    help="also diagnose each baseline log against a calibration on the other baseline logs "
                         "(controls: what the loop reports on known-good flights); written to DIR/controls/")
    ap.add_argument("--pool", action="store_true",
                    help="also diagnose the logs of each directory together (one condition per directory): a pooled "
                         "report per directory in DIR/pooled__<name>/ with the confidence of a consistent shift")
    ap.add_argument("--max-nrmse", type=float, default=None,
                    help="goodness-of-fit gate: largest held-out NRMSE any channel of the baseline calibration may "
                         "keep (default per vehicle: " + ", ".join(f"{k} {v:g}" for k, v in MAX_NRMSE.items()) + ")")
    ap.add_argument("--force", action="store_true",
                    help="diagnose even when the calibration fails the goodness-of-fit gate")
    ap.add_argument("--no-plots", action="store_true")
    ap.add_argument("--quiet", action="store_true")
    ap.add_argument("--verbose", action="store_true", help="also print the candidate tables")
    try:
        args = ap.parse_args(rest)
    except SystemExit as exc:
        return 2 if exc.code else 0
    prog = _Progress(args.quiet)
    from sixdof.identify.calibrated import calibrate, diagnose, load_calibration, save_calibration
    from sixdof.identify.calibrated import make_model
    from sixdof.identify.loop import LoopConfig, report_extra
    from sixdof.identify.report import build_report, goodness_of_fit, verdict, write_report

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    max_nrmse = args.max_nrmse if args.max_nrmse is not None else MAX_NRMSE[args.vehicle]
    gate: dict[str, Any] | None = None
    cfg = LoopConfig(folds=args.folds, max_effects=args.max_effects, min_improvement=args.min_improvement,
                     progress=(prog if args.verbose else None))
    if args.vehicle in ("auv", "rov"):  # fewer, warm-started iterations for the costlier simulation fit
        from sixdof.identify.marine_sim_model import MarineSimModel

        cfg = dataclasses.replace(cfg, **MarineSimModel.LOOP_SETTINGS)
    unusable: list[dict[str, str]] = []
    controls: list[dict[str, Any]] = []
    t_all = time.perf_counter()

    # ---- calibration
    if args.calibration:
        try:
            cal = load_calibration(args.calibration)
        except ValueError as exc:
            sys.stderr.write(f"error: {_one_line(exc)}\n")
            return 2
        if cal.vehicle != args.vehicle:
            sys.stderr.write(f"error: {args.calibration} is a {cal.vehicle} calibration, not {args.vehicle}\n")
            return 2
        prog(f"using calibration {args.calibration} ({', '.join(cal.effect_keys) or 'no effects'})")
        cal_model = cal.model()
        fit = str(cal.model_config.get("fit", "equation"))
    else:
        if not baseline:
            sys.stderr.write("error: give --baseline LOGS (known-good flights) or --calibration FILE\n")
            return 2
        parts = []
        model = None
        fit = args.fit
        for k, path in enumerate(baseline, 1):
            prog(f"baseline {k}/{len(baseline)}: reading {path}")
            try:
                d, m = _prepare(args.vehicle, path, prog, fit)
            except (ValueError, OSError) as exc:
                reason = _one_line(exc)
                unusable.append({"file": path, "reason": reason, "role": "baseline"})
                sys.stderr.write(f"unusable: {reason}\n")
                continue
            parts.append(d)
            model = model or m
        if not parts:
            sys.stderr.write(f"error: none of the {len(baseline)} baseline log(s) is usable\n")
            return 2
        model = model or make_model(args.vehicle, {"fit": fit} if args.vehicle in ("auv", "rov") else None)
        prog(f"calibrating on {len(parts)} baseline log(s), {sum(p.duration for p in parts):.1f} s airborne")
        t0 = time.perf_counter()
        cal, res = calibrate(model, parts, cfg)
        rep = build_report(res, vehicle=args.vehicle, role="calibration",
                           unusable=[u for u in unusable if u["role"] == "baseline"],
                           runtime_s=time.perf_counter() - t0)
        gate = goodness_of_fit(rep, max_nrmse)
        gate["forced"] = bool(args.force) and not gate["passed"]
        rep["gate"] = gate
        gate_failed = not gate["passed"]
        cal_path = save_calibration(cal, out / ("calibration/calibrated_rejected.json" if gate_failed and not args.force
                                                else "calibrated.json"))
        cal.source = str(cal_path)
        rep["calibration"] = json.loads(cal_path.read_text())
        if gate_failed and not args.force:
            rep["not_diagnosed"] = list(diagnose_logs)
        for line in rep["at_bound_notes"]:
            sys.stderr.write(f"{line}\n")
        write_report(rep, out / "calibration", res, plots=not args.no_plots)
        prog(f"calibration: {', '.join(cal.effect_keys) or 'no effects added'}; held-out NRMSE "
             f"{rep['error_before']['overall']['nrmse_mean']:.3g} -> {rep['error_after']['overall']['nrmse_mean']:.3g} "
             f"({time.perf_counter() - t0:.1f} s); wrote {cal_path}")
        if gate_failed:
            sys.stderr.write(f"{gate['message']}\n")
            if not args.force:
                for path in diagnose_logs:
                    sys.stderr.write(f"not diagnosed: {path} (the calibration failed the goodness-of-fit gate)\n")
                summary = {"schema": "sixdof.identify.summary/1", "vehicle": args.vehicle, "calibration": None,
                           "rejected_calibration": str(cal_path), "gate": gate,
                           "baseline": cal.baseline.get("files", []), "calibration_effects": cal.effect_keys,
                           "logs": [{"file": p_, "status": "not diagnosed",
                                     "reason": "the calibration failed the goodness-of-fit gate"}
                                    for p_ in diagnose_logs],
                           "unusable": unusable, "runtime_s": time.perf_counter() - t_all}
                from sixdof.identify.calibrated import _jsonable

                (out / "report.json").write_text(json.dumps(_jsonable(summary), indent=2))
                sys.stderr.write("error: the calibration fails the goodness-of-fit gate (--force diagnoses anyway)\n")
                return 3
        cal_model = model
        if args.loo and len(parts) >= 3:
            for k in range(len(parts)):
                t0 = time.perf_counter()
                others = [p for j, p in enumerate(parts) if j != k]
                name = Path(parts[k].sources[0]["file"]).stem if parts[k].sources else f"log{k}"
                prog(f"control {k + 1}/{len(parts)}: {name} against a calibration on the other {len(others)}")
                m_k = make_model(args.vehicle, cal.model_config) if args.vehicle in ("px4", "auv", "rov") \
                    else make_model(args.vehicle)
                cal_k, _ = calibrate(m_k, others, cfg)
                res_k = diagnose(cal_k, parts[k], cfg, model=m_k)
                rep_k = build_report(res_k, vehicle=args.vehicle, role="diagnosis", calibration=cal_k,
                                     runtime_s=time.perf_counter() - t0, extra={**report_extra(res_k), "control": True})
                write_report(rep_k, out / "controls" / name, res_k, plots=not args.no_plots)
                prog(f"  -> control {name}: " + ("; ".join(_effect_brief(e) for e in rep_k["effects"]) or "no effect"))
                controls.append({"file": parts[k].sources[0]["file"] if parts[k].sources else name,
                                 "effects": rep_k["effects"], "error_before": rep_k["error_before"]["overall"],
                                 "error_after": rep_k["error_after"]["overall"],
                                 "unexplained": rep_k["unexplained"]["statement"],
                                 "dominant_frequency_hz": rep_k["unexplained"]["dominant_frequency_hz"],
                                 "verdict": rep_k.get("verdict"), "nuisance": rep_k.get("nuisance")})

    # ---- diagnosis
    summaries: list[dict[str, Any]] = []
    reports = []
    verdict_lines: list[str] = []
    pool_data: dict[str, list[tuple[str, Any]]] = {}
    for k, path in enumerate(diagnose_logs, 1):
        prog(f"diagnose {k}/{len(diagnose_logs)}: {path}")
        t0 = time.perf_counter()
        try:
            d, m = _prepare(args.vehicle, path, prog, fit)
        except (ValueError, OSError) as exc:
            reason = _one_line(exc)
            unusable.append({"file": path, "reason": reason, "role": "diagnose"})
            sys.stderr.write(f"unusable: {reason}\n")
            summaries.append({"file": path, "status": "unusable", "reason": reason})
            continue
        if args.vehicle == "px4" and m is not None:
            import numpy as np

            mm: Any = cal.model()
            if mm.rotor_xy.shape != m.rotor_xy.shape or not np.allclose(mm.rotor_xy, m.rotor_xy, rtol=1e-3, atol=1e-6):
                reason = (f"{path}: rotor geometry (CA_ROTORi_PX/PY) differs from the calibration's: another "
                          "airframe; calibrate it on its own known-good flights")
                unusable.append({"file": path, "reason": reason, "role": "diagnose"})
                sys.stderr.write(f"unusable: {reason}\n")
                summaries.append({"file": path, "status": "unusable", "reason": reason})
                continue
        res = diagnose(cal, d, cfg, model=cal_model)
        dt = time.perf_counter() - t0
        pool_data.setdefault(str(Path(path).parent), []).append((path, d))
        rep = build_report(res, vehicle=args.vehicle, role="diagnosis", calibration=cal, runtime_s=dt,
                           extra={**report_extra(res), **({"gate": gate} if gate is not None and not gate["passed"]
                                                          else {})})
        if gate is not None and not gate["passed"]:
            rep["verdict"] = verdict(rep)
        sub = out / Path(path).stem if len(diagnose_logs) > 1 else out
        if len(diagnose_logs) > 1:
            stem = Path(path).stem
            cond = Path(path).parent.name
            sub = out / f"{cond}__{stem}"
        write_report(rep, sub, res, plots=not args.no_plots)
        dt_total = time.perf_counter() - t0
        reports.append(rep)
        eff = "; ".join(_effect_brief(e) for e in rep["effects"]) or "no effect"
        prog(f"  -> {eff}; held-out NRMSE {rep['error_before']['overall']['nrmse_mean']:.3g} -> "
             f"{rep['error_after']['overall']['nrmse_mean']:.3g}; {rep['unexplained']['statement']} "
             f"({dt:.1f} s analysis, {dt_total:.1f} s with report and figures)")
        for line in rep["at_bound_notes"]:
            sys.stderr.write(f"{Path(path).name}: {line}\n")
        verdict_lines.append(f"verdict for {Path(path).name}: {rep['verdict']['sentence']}")
        verdict_lines += [f"  caveat: {c}" for c in rep["verdict"]["caveats"]]
        summaries.append({"file": path, "status": "ok", "report": str(sub / "report.json"), "effects": rep["effects"],
                          "verdict": rep["verdict"],
                          "error_before": rep["error_before"]["overall"], "error_after": rep["error_after"]["overall"],
                          "unexplained": rep["unexplained"]["statement"],
                          "dominant_frequency_hz": rep["unexplained"]["dominant_frequency_hz"], "runtime_s": dt,
                          "runtime_with_report_s": dt_total, "best_rejected_candidate": rep.get("best_rejected_candidate")})
    pooled: list[dict[str, Any]] = []
    if args.pool:  # ---- pooled diagnosis: the usable logs of each directory together
        for folder, items in pool_data.items():
            if len(items) < 2:
                continue
            t0 = time.perf_counter()
            name = Path(folder).name or "logs"
            prog(f"pooled diagnosis of {len(items)} logs in {folder}")
            res = diagnose(cal, [d for _, d in items], cfg, model=cal_model)
            dt = time.perf_counter() - t0
            rep = build_report(res, vehicle=args.vehicle, role="diagnosis", calibration=cal, runtime_s=dt,
                               extra={**report_extra(res), "pooled": {"directory": folder, "n_flights": len(items),
                                                                      "files": [p_ for p_, _ in items]},
                                      **({"gate": gate} if gate is not None and not gate["passed"] else {})})
            sub = out / f"pooled__{name}"
            write_report(rep, sub, res, plots=not args.no_plots)
            prog(f"  -> pooled {name}: " + ("; ".join(_effect_brief(e) for e in rep["effects"]) or "no effect")
                 + f" ({dt:.1f} s)")
            verdict_lines.append(f"verdict for {name} (pooled, {len(items)} flights): {rep['verdict']['sentence']}")
            verdict_lines += [f"  caveat: {c}" for c in rep["verdict"]["caveats"]]
            pooled.append({"directory": folder, "files": [p_ for p_, _ in items], "report": str(sub / "report.json"),
                           "effects": rep["effects"], "verdict": rep["verdict"], "nuisance": rep.get("nuisance"),
                           "runtime_s": dt})
    if len(diagnose_logs) > 1 or (not diagnose_logs and (unusable or controls)):
        summary = {"schema": "sixdof.identify.summary/1", "vehicle": args.vehicle, "calibration": cal.source,
                   "baseline": cal.baseline.get("files", []), "calibration_effects": cal.effect_keys,
                   "logs": summaries, "controls": controls, "unusable": unusable, "pooled": pooled,
                   "runtime_s": time.perf_counter() - t_all}
        from sixdof.identify.calibrated import _jsonable

        (out / "report.json").write_text(json.dumps(_jsonable(summary), indent=2))
    elif len(diagnose_logs) == 1 and not reports:
        from sixdof.identify.calibrated import _jsonable

        (out / "report.json").write_text(json.dumps(_jsonable(
            {"schema": "sixdof.identify.summary/1", "vehicle": args.vehicle, "logs": summaries,
             "unusable": unusable}), indent=2))
    prog(f"done in {time.perf_counter() - t_all:.1f} s; reports in {out}")
    for line in verdict_lines:  # the plain verdicts last, one per diagnosed log
        sys.stderr.write(line + "\n")
    if unusable:
        sys.stderr.write(f"error: {len(unusable)} input log(s) unusable (see above)\n")
        return 2
    return 0


def _effect_brief(e: dict[str, Any]) -> str:
    loc = ""
    if "rotor" in e:
        loc = f" rotor {e['rotor']} k={e['thrust_factor']:.3f}"
    elif "offset_m" in e:
        loc = " offset [" + ", ".join(f"{1000 * v:.2f}" for v in e["offset_m"][:2]) + "] mm"
    else:
        loc = " " + ", ".join(f"{p['name']}={p['value']:.4g}" for p in e["parameters"])
    return f"{e['name']}{loc}"


if __name__ == "__main__":
    sys.exit(main())

"""Marine calibration loop on a plant that is not our model: ``python -m sixdof.benchmarks.identify_marine``.

Logs come from :mod:`sixdof.benchmarks.plants.remus_independent` (its own fin-lift law, no Munk moment,
actuator lags and rate limits, its own propeller and damping laws and autopilot; see that module), written
as CSV in the project schema and run through the CLI a user runs (``python -m sixdof.identify --vehicle
auv``, in-process ``main``): calibrate on two clean logs, then diagnose a clean log and logs with an
undeclared current, buoyancy excess and rudder damage. Prints one table: per case the truth, the first
effect named, its value, the relative error, and the wall time of the calibration (with its phases: the
structural fit, each iteration of the loop, the final fit) and of each diagnosis.

``--duration`` [s] and ``--rate`` [Hz] set the logs (default 300 s at 50 Hz, the issue's figures).
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path
from typing import Any

#: the diagnosed cases: name -> (plant scenario keyword arguments, expected first effect key or None)
CASES: dict[str, tuple[dict[str, Any], str | None]] = {
    "clean": ({}, None),
    "current": ({"current_ned": (0.2, 0.1)}, "ocean_current"),
    "buoyancy": ({"buoyancy_excess": 3.0}, "buoyancy_offset"),
    "rudder_damage": ({"fin_damage": {"rudder": 0.4}}, "fin_effectiveness@rudder"),
}


def _value_error(case: str, kw: dict[str, Any], eff: dict[str, Any], cal_theta: dict[str, float]) -> tuple[str, float]:
    """(value text, relative error) of the first effect against the plant's truth."""
    vals = {p["name"]: float(p["value"]) for p in eff.get("parameters", [])}
    if case == "current":
        tn, te = kw["current_ned"]
        n, e = vals.get("current_n", 0.0), vals.get("current_e", 0.0)
        err = ((n - tn) ** 2 + (e - te) ** 2) ** 0.5 / (tn * tn + te * te) ** 0.5
        return f"current ({n:.3f}, {e:.3f}) m/s", err
    if case == "buoyancy":
        b = vals.get("buoyancy_offset", 0.0)
        return f"{b:.2f} N", abs(b - kw["buoyancy_excess"]) / abs(kw["buoyancy_excess"])
    if case == "rudder_damage":
        k = vals.get("fin_effectiveness_rudder", 1.0) / cal_theta.get("fin_effectiveness_rudder", 1.0)
        want = 1.0 - kw["fin_damage"]["rudder"]
        return f"rudder lift x{k:.3f} of the calibration", abs(k - want) / want
    return "-", 0.0


def run(out: Path, *, duration: float = 300.0, rate: float = 50.0, baseline_seeds: tuple[int, ...] = (0, 1),
        quiet: bool = True) -> dict[str, Any]:
    """Write the logs under ``out``, run the CLI, return {rc, calibration_s, wall_s, rows, report}."""
    from sixdof.benchmarks.plants.remus_independent import write_log
    from sixdof.identify.__main__ import main

    out.mkdir(parents=True, exist_ok=True)
    logs = out / "logs"
    (logs / "baseline").mkdir(parents=True, exist_ok=True)
    (logs / "diagnose").mkdir(parents=True, exist_ok=True)
    base = [write_log(logs / "baseline" / f"clean_{s}.csv", seed=s, duration=duration, rate=rate)
            for s in baseline_seeds]
    diag = []
    for i, (case, (kw, _)) in enumerate(CASES.items()):
        diag.append(write_log(logs / "diagnose" / f"{case}.csv", seed=100 + i, duration=duration, rate=rate, **kw))
    args = ["--vehicle", "auv", "--out", str(out / "result"), "--no-plots", "--baseline",
            *map(str, base), "--", *map(str, diag)]
    if quiet:
        args.insert(0, "--quiet")
    load0 = os.getloadavg()[0]
    t0 = time.perf_counter()
    rc = main(args)
    wall = time.perf_counter() - t0
    load1 = os.getloadavg()[0]
    res = out / "result"
    summary = json.loads((res / "report.json").read_text())
    cal_rep = json.loads((res / "calibration" / "report.json").read_text())
    cal_theta = json.loads((res / "calibrated.json").read_text())["theta"] if (res / "calibrated.json").exists() else {}
    rows = []
    for (case, (kw, want)), rec in zip(CASES.items(), summary.get("logs", [])):
        effects = rec.get("effects", []) if rec.get("status") == "ok" else []
        first = effects[0] if effects else None
        text, err = _value_error(case, kw, first, cal_theta) if first is not None and first["key"] == want else ("-", float("nan"))
        rows.append({"case": case, "truth": kw, "expected": want, "effects": [e["key"] for e in effects],
                     "first": first["key"] if first else None, "value": text, "rel_error": err,
                     "ok": (not effects) if want is None else (first is not None and first["key"] == want and err <= 0.25),
                     "runtime_s": rec.get("runtime_s")})
    return {"rc": rc, "calibration_s": cal_rep.get("runtime_s"), "calibration_phases_s": cal_rep.get("timing_s", {}),
            "wall_s": wall, "load_avg": (load0, load1), "rows": rows,
            "calibration_effects": summary.get("calibration_effects", []), "gate": cal_rep.get("gate"),
            "nrmse_after": {k: v["nrmse"] for k, v in cal_rep["error_after"]["channels"].items()}}


def table(result: dict[str, Any]) -> str:
    lines = [f"calibration on 2 clean logs: {result['calibration_s']:.1f} s; effects "
             f"{', '.join(result['calibration_effects']) or 'none'}; gate "
             f"{'passed' if (result['gate'] or {}).get('passed') else 'FAILED'}; held-out NRMSE "
             + ", ".join(f"{k} {v:.2f}" for k, v in result["nrmse_after"].items()),
             "calibration phases: " + ", ".join(f"{k.replace('_', ' ')} {v:.1f} s"
                                                for k, v in result.get("calibration_phases_s", {}).items()
                                                if k not in ("total", "selection")),
             "| case | truth | effects named (in order) | first effect's value | error | diagnosis s | ok |",
             "|---|---|---|---|---|---|---|"]
    for r in result["rows"]:
        err = "-" if r["rel_error"] != r["rel_error"] or r["expected"] is None else f"{100 * r['rel_error']:.0f} %"
        lines.append(f"| {r['case']} | {r['truth'] or 'none'} | {', '.join(r['effects']) or 'none'} | {r['value']} | "
                     f"{err} | {r['runtime_s']:.1f} | {'yes' if r['ok'] else 'NO'} |")
    lines.append(f"CLI exit {result['rc']}, wall {result['wall_s']:.1f} s (with log reading and reports); load "
                 f"average {result['load_avg'][0]:.1f} before, {result['load_avg'][1]:.1f} after ({os.cpu_count()} "
                 "cores)")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m sixdof.benchmarks.identify_marine", description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration", type=float, default=300.0, help="log length [s]")
    ap.add_argument("--rate", type=float, default=50.0, help="log rate [Hz]")
    ap.add_argument("--out", default=None, help="keep the logs and reports here (default: a temporary folder)")
    args = ap.parse_args(argv)
    if args.out:
        res = run(Path(args.out), duration=args.duration, rate=args.rate)
    else:
        with tempfile.TemporaryDirectory() as d:
            res = run(Path(d), duration=args.duration, rate=args.rate)
    print(table(res))
    return 0 if all(r["ok"] for r in res["rows"]) and res["rc"] == 0 else 1


if __name__ == "__main__":
    raise SystemExit(main())

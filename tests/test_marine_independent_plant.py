"""The marine calibration loop on data from a plant that is not our model (issue 12).

Logs of :mod:`sixdof.benchmarks.plants.remus_independent` (another fin-lift law with stall, no Munk moment,
fin and shaft lags with rate limits, its own propeller, damping and autopilot) go through the CLI
(``python -m sixdof.identify --vehicle auv``, simulation-error fit): a calibration on two clean logs must pass
the goodness-of-fit gate, and the diagnosis of logs with an undeclared current, buoyancy excess and rudder
damage must name each first with its value within 25 % of the plant's truth, and add nothing on a clean log.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from sixdof.benchmarks.identify_marine import CASES, run, table

DURATION = 180.0  # s per log at 50 Hz (the benchmark runs the 300 s logs; the same four cases pass there)


@pytest.fixture(scope="module")
def result(tmp_path_factory: pytest.TempPathFactory) -> dict:
    return run(Path(tmp_path_factory.mktemp("marine_plant")), duration=DURATION)


def test_calibration_explains_its_baseline(result):
    assert result["gate"] is not None and result["gate"]["passed"], table(result)
    assert result["rc"] == 0, table(result)


@pytest.mark.parametrize("case", list(CASES))
def test_each_defect_named_first_within_25_percent(result, case):
    row = next(r for r in result["rows"] if r["case"] == case)
    if row["expected"] is None:
        assert row["effects"] == [], table(result)
    else:
        assert row["first"] == row["expected"], table(result)
        assert row["rel_error"] <= 0.25, table(result)

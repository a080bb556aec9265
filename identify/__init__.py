"""sixdof.identify: measured-data loop (log readers, data preparation; calibration modules build on these).

Readers return a :class:`FlightLog`; :func:`load_log` dispatches on extension / magic bytes:
``.bin`` Crazyflie uSD (:mod:`.crazyflie`), ``.ulg`` PX4 ULog (:mod:`.ulog`), ``.csv``/``.parquet`` project
schema (:mod:`.csvlog`). :mod:`.prepare` aligns signals on a common grid and selects usable segments.
"""

from sixdof.identify.logs import (
    KNOWN_UNITS,
    FlightLog,
    LogFormatError,
    MissingSignalsError,
    Signal,
    check_unit,
    convert_units,
    load_log,
)
from sixdof.identify.crazyflie import (
    CONTROLLER_USE,
    MOTOR_USE,
    detect_kind,
    encode_crazyflie_log,
    parse_crazyflie_bytes,
    parse_logging_config,
    read_crazyflie_log,
)
from sixdof.identify.ulog import DEFAULT_TOPICS as ULOG_DEFAULT_TOPICS
from sixdof.identify.ulog import read_ulog
from sixdof.identify.csvlog import read_csv_log, write_csv_log
from sixdof.identify.prepare import (
    Dataset,
    Predicate,
    airborne,
    all_of,
    any_of,
    crazyflie_airborne,
    find_intervals,
    flag,
    prepare,
    px4_airborne,
    resample,
    select_segments,
    threshold,
    uniform_grid,
)

__all__ = [
    "KNOWN_UNITS", "FlightLog", "LogFormatError", "MissingSignalsError", "Signal", "check_unit", "convert_units",
    "load_log",
    "CONTROLLER_USE", "MOTOR_USE", "detect_kind", "encode_crazyflie_log", "parse_crazyflie_bytes",
    "parse_logging_config", "read_crazyflie_log",
    "ULOG_DEFAULT_TOPICS", "read_ulog",
    "read_csv_log", "write_csv_log",
    "Dataset", "Predicate", "airborne", "all_of", "any_of", "crazyflie_airborne", "find_intervals", "flag",
    "prepare", "px4_airborne", "resample", "select_segments", "threshold", "uniform_grid",
]

# --- calibration loop (effects, fit, residual analysis, selection loop, reports, calibrated parameters)
from sixdof.identify.model_data import Effect, ModelData, ParamSpec, UnusableDataError, concat_data  # noqa: E402
from sixdof.identify.greybox import GreyBoxModel  # noqa: E402
from sixdof.identify.marine_model import MarineModel  # noqa: E402
from sixdof.identify.quad_model import QuadModel  # noqa: E402
from sixdof.identify.quad_state_model import QuadStateModel  # noqa: E402
from sixdof.identify.quad_logs import QUAD_STATE_COLUMNS, crazyflie_data, px4_data, px4_model, quad_log, quad_log_data  # noqa: E402
from sixdof.identify.mapping import params_from_theta  # noqa: E402
from sixdof.identify.marine_logs import marine_data, marine_log, marine_log_data  # noqa: E402
from sixdof.identify.fit import FitResult, fit  # noqa: E402
from sixdof.identify.residuals import analyze_residuals, error_metrics  # noqa: E402
from sixdof.identify.loop import LoopConfig, LoopResult, run_loop  # noqa: E402
from sixdof.identify.calibrated import (  # noqa: E402
    Calibration, calibrate, diagnose, load,
    load_calibration, save_calibration, to_params,
)
from sixdof.identify.report import build_report, validate_report, write_report  # noqa: E402

__all__ += [
    "Effect", "GreyBoxModel", "MarineModel", "ModelData", "ParamSpec", "QuadModel", "QuadStateModel", "UnusableDataError",
    "QUAD_STATE_COLUMNS", "quad_log", "quad_log_data", "params_from_theta",
    "concat_data", "crazyflie_data", "marine_data", "marine_log", "marine_log_data", "px4_data", "px4_model", "FitResult", "fit",
    "analyze_residuals", "error_metrics", "LoopConfig", "LoopResult", "run_loop",
    "Calibration", "calibrate", "diagnose", "load",
    "load_calibration", "save_calibration", "to_params", "build_report", "validate_report",
    "write_report",
]

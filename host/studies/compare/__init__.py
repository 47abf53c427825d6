"""``canarm compare``: the paper's experiments, every controller through the real bench.

:mod:`.matrix` says which runs (cells, closed curves, ablations) and their worlds;
:mod:`.execution` runs them, resumably. The batch framework they share with ``faults`` and
``sweep`` lives in host.studies.batch, .store, .identity and .runner; its names are
re-exported here for the callers that know them from this module.
"""

from host.studies.batch import BatchInterrupted, resume, run_in_workers
from host.studies.compare.execution import execute, run_compare, summarise, write_results
from host.studies.compare.matrix import (
    ABLATIONS,
    AMPLITUDES,
    CASES,
    CLOSED_CURVE_LAPS,
    CLOSED_CURVE_PERIOD_S,
    CLOSED_CURVE_TRAJECTORY,
    RESULT_COLUMNS,
    RunSpec,
    matrix,
    scenario_toml,
)
from host.studies.identity import (
    builtin_scenarios_dir,
    code_identity,
    controller_config,
    resolved_scenario,
    source_commit,
)
from host.studies.runner import UNSTABLE_ERROR_M, WINDOW_S, record_metrics, run_through_bench
from host.studies.store import (
    RUNS_DIR,
    forget_run,
    save_trace,
    store_row,
    stored_row,
    write_csv,
)

__all__ = [
    "ABLATIONS",
    "AMPLITUDES",
    "CASES",
    "CLOSED_CURVE_LAPS",
    "CLOSED_CURVE_PERIOD_S",
    "CLOSED_CURVE_TRAJECTORY",
    "RESULT_COLUMNS",
    "RUNS_DIR",
    "UNSTABLE_ERROR_M",
    "WINDOW_S",
    "BatchInterrupted",
    "RunSpec",
    "builtin_scenarios_dir",
    "code_identity",
    "controller_config",
    "execute",
    "forget_run",
    "matrix",
    "record_metrics",
    "resolved_scenario",
    "resume",
    "run_compare",
    "run_in_workers",
    "run_through_bench",
    "save_trace",
    "scenario_toml",
    "source_commit",
    "store_row",
    "stored_row",
    "summarise",
    "write_csv",
    "write_results",
]

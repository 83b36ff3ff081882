"""Studies at scale on Dask distributed: Monte-Carlo robustness, reach maps, gain sweeps.

::

    from qm_pin.studies import StudyDefinition, parse_factor, run_study, load_results
    d = StudyDefinition("robustness", (parse_factor("m=normal(0,0.05)"),
                                       parse_factor("payload=uniform(0,0.02)")),
                        runs=200, seed=1, scenario={"t_final": 7.0})
    run_study(d, "out/robust")              # embedded loopback LocalCluster, one worker/core
    df = load_results("out/robust")         # pandas, one row per run

Modules: :mod:`.definition` (factors, rows, seeds, TOML study files), :mod:`.runner`
(what a worker runs; the one adapter to the simulator), :mod:`.engine` (Dask cluster,
chunks, incremental Parquet, resume), :mod:`.report` (totals, Wilson interval, figures).
"""

from .definition import (KINDS, Factor, StudyDefinition, StudyError, default_factors,
                         load_study_file, parse_factor)
from .engine import StudyRun, done_rows, load_results, run_study
from .report import wilson_interval

__all__ = ["KINDS", "Factor", "StudyDefinition", "StudyError", "StudyRun", "default_factors",
           "done_rows", "load_results", "load_study_file", "parse_factor", "run_study",
           "wilson_interval"]

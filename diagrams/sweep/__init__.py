"""Sweeps: scenario (or recorded dataset) x strategy x seed grids, run on Dask.

A sweep file names what to run; every combination is one task, a whole
palpation session (``diagrams.session.run_session``) or a replay on recorded
data (``systems.estimation.replay.replay``). Tasks run on a Dask
``distributed`` cluster: by default a ``LocalCluster`` on this machine
(loopback only), or any scheduler by its address. A task crosses the wire as
a small frozen dataclass and a function named by its module; each worker
builds its own Drake diagrams.

As each task finishes its row is appended to ``results.csv`` in the output
folder (flushed to disk at once), and its session's own files are in
``runs/<task id>/``. Started again on the same folder, a sweep skips the
tasks already there, so an interrupted sweep resumes where it stopped and
ends with the same table as an uninterrupted one. A task that fails is
recorded with its error, and the sweep goes on.

A sweep file (YAML)::

    name: strategies                # optional, for the report
    scenarios: [multimodal, silicone_artery]   # ``palpate scenarios``
    datasets: [whole_region_model_v2]          # recorded sets, replayed
    strategies: [ei, lse, joint, ucb, maxvar, uniform, grid]
    gp: [fixed, ml]                 # the GP's hyperparameters (default fixed)
    seeds: 20                       # 0 .. 19; or a list: [0, 4, 7]
    fidelity: quasistatic           # or dynamic, or a list of both
    probes: 119                     # all probes, design included (default:
                                    # the scenario's; 119 for a dataset)
    checkpoints: [20, 40, 60, 100]  # strategy probes after the design at
                                    # which the map is scored
    iou_target: 0.8                 # count the probes to reach this IoU
    deformation: affine             # the CMU's depth model (or linear)
"""

from diagrams.sweep.results import RESULTS_FILE, ResultsFile, read_results, result_columns
from diagrams.sweep.runner import (
    CONNECT_TIMEOUT_S,
    SweepOutcome,
    local_cluster,
    run_sweep,
    run_task,
)
from diagrams.sweep.spec import (
    DATASET_INITIAL,
    DATASET_PROBES,
    FIELDS,
    Sweep,
    SweepError,
    SweepTask,
    load_sweep,
    parse_sweep,
)

__all__ = [
    "CONNECT_TIMEOUT_S",
    "DATASET_INITIAL",
    "DATASET_PROBES",
    "FIELDS",
    "RESULTS_FILE",
    "ResultsFile",
    "Sweep",
    "SweepError",
    "SweepOutcome",
    "SweepTask",
    "load_sweep",
    "local_cluster",
    "parse_sweep",
    "read_results",
    "result_columns",
    "run_sweep",
    "run_task",
]

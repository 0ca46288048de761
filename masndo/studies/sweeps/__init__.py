"""Parameter sweeps and Monte Carlo studies on dask.distributed.

- `spec`: sweep files (a base scenario plus grids, zipped lists and
  random draws) and their runs, each identified by a stable hash;
- `execute`: running them on an embedded `LocalCluster` or an existing
  Dask cluster, in tasks of several runs (one fused batch where the fast
  path can batch them);
- `store`: the output folder, written incrementally and never partly,
  which a re-run resumes;
- `report`: the figures and tables of `masndo sweep-report`.
"""

from masndo.studies.sweeps.spec import Run, Sweep, SweepError, load_sweep, parse_sweep
from masndo.studies.sweeps.execute import plan_tasks, run_sweep
from masndo.studies.sweeps.store import ResultStore, read_results

__all__ = ["Run", "Sweep", "SweepError", "load_sweep", "parse_sweep",
           "plan_tasks", "run_sweep", "ResultStore", "read_results"]

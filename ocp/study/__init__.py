"""Planning studies: grids of point-to-point problems (actuators x payloads x tasks) run on a
Dask cluster, resumable, with one results table (docs/sweeps.md).

``Study`` is the definition (:mod:`.definition`), :mod:`.robots` builds a task's robot,
payload and actuators from its data, :mod:`.tasks` is the seeded generator of reachable tasks,
:mod:`.execute` the run on Dask (:mod:`.cluster` where, :mod:`.solver_process` and
:mod:`.solve` the solve in each worker), :mod:`.storage` the study directory, :mod:`.results`
the table and figures, :mod:`.cli` the ``pga-casadi study`` command. Imports run one way
(definition -> execute -> results -> storage; robots is a leaf). Dask is imported only when a
study runs.
"""

from .definition import Study
from .execute import RunReport
from .results import read_table, status

__all__ = ["Study", "RunReport", "read_table", "status"]

"""The benchmark: the paper's tables as sweeps of cells, a resumable parallel runner and an rliable report.

CLI: ``python -m sb3_dex.benchmark run|status|report`` (see ``--help``).
"""

from sb3_dex.benchmark.cells import SWEEPS, Cell, make_cells, parse_seeds, parse_tasks, preset_cells
from sb3_dex.benchmark.runner import run_sweep, status

__all__ = ["SWEEPS", "Cell", "make_cells", "parse_seeds", "parse_tasks", "preset_cells", "run_sweep", "status"]

"""The end-to-end benchmark: one trial, the runner and its reports.

Task specs are read by :mod:`redsim.episode.tasks` (the dm_control suite reads the
same ones); ``load_task`` and ``task_names`` are re-exported here for convenience.
"""

from redsim.benchmark.runner import BenchConfig, run_benchmark
from redsim.episode.tasks import TaskSpec, load_task, task_names

__all__ = ["BenchConfig", "TaskSpec", "load_task", "run_benchmark", "task_names"]

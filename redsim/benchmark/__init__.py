"""The end-to-end benchmark: task specs, one trial, the runner and its reports."""

from redsim.benchmark.runner import BenchConfig, run_benchmark
from redsim.benchmark.tasks import TaskSpec, load_task, task_names

__all__ = ["BenchConfig", "TaskSpec", "load_task", "run_benchmark", "task_names"]

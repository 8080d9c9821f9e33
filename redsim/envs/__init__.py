"""The viewpoint MDP over the Real Embodied Simulator (dm_env and batched numpy)."""

from redsim.envs.rewards import ACTION_NAMES, NUM_ACTIONS, Action
from redsim.envs.viewpoint import BatchedViewpointEnv, ViewpointEnv, ViewpointTaskConfig

__all__ = [
    "ACTION_NAMES",
    "NUM_ACTIONS",
    "Action",
    "BatchedViewpointEnv",
    "ViewpointEnv",
    "ViewpointTaskConfig",
]

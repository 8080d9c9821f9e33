"""The Real Embodied Simulator and the viewpoint MDP on it (dm_env and batched numpy)."""

from redsim.envs.rewards import ACTION_NAMES, NUM_ACTIONS, Action
from redsim.envs.simulator import EmbodiedSimulator, NoiseConfig
from redsim.envs.viewpoint import BatchedViewpointEnv, ViewpointEnv, ViewpointTaskConfig

__all__ = [
    "ACTION_NAMES",
    "NUM_ACTIONS",
    "Action",
    "BatchedViewpointEnv",
    "EmbodiedSimulator",
    "NoiseConfig",
    "ViewpointEnv",
    "ViewpointTaskConfig",
]

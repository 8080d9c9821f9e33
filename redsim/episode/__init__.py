"""The episode layer under the benchmark and the dm_control suite.

One place for what every active-grasping episode shares, whoever runs it:

* :mod:`~redsim.episode.rules`: :class:`EpisodeRules` (start view, target, delta,
  step cap, the achievable filter) and the one batched episode chooser;
* :mod:`~redsim.episode.tasks`: the task specs (``tasks/*.toml``) that name the
  scenes, the rules and the success criteria;
* :mod:`~redsim.episode.scenes`: a live trial's scene and visibility table, cached;
* :mod:`~redsim.episode.grasp`: planning on the grasp view and the ranked-grasp loop.

The submodules are imported where they are used (``from redsim.episode.rules import
EpisodeRules``); this package imports nothing, so the dataset envs can use the
rules without loading the robot stack.
"""

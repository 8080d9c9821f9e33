"""redsim's dm_control task suite: ``load(domain_name, task_name)``.

    from redsim import suite
    env = suite.load("active_grasp", "red_clutter", task_kwargs={"random": 0})
    ts = env.reset()

``ALL_TASKS`` lists the ``(domain, task)`` pairs; unknown names raise a
``ValueError`` (an :class:`~redsim.errors.UnknownNameError`) listing the valid ones.
"""

from __future__ import annotations

from typing import Any

from dm_control.rl import control

from redsim.errors import UnknownNameError
from redsim.suite import active_grasp

_DOMAINS = {"active_grasp": active_grasp}

ALL_TASKS: tuple[tuple[str, str], ...] = tuple(
    (domain_name, task_name)
    for domain_name, domain in _DOMAINS.items()
    for task_name in domain.SUITE
)
TASKS_BY_DOMAIN: dict[str, tuple[str, ...]] = {name: tuple(d.SUITE) for name, d in _DOMAINS.items()}


def load(
    domain_name: str,
    task_name: str,
    task_kwargs: dict[str, Any] | None = None,
    environment_kwargs: dict[str, Any] | None = None,
) -> control.Environment:
    """A ``dm_control.rl.control.Environment`` for ``(domain_name, task_name)``.

    ``task_kwargs`` go to the task (``random`` seed, ``planner``, ``detector``,
    ``height``/``width``, ``num_points``, ``images``, ``rgb``, ``observe_from``,
    ``data``); ``environment_kwargs`` to ``control.Environment``.
    """
    if domain_name not in _DOMAINS:
        raise UnknownNameError("domain", domain_name, _DOMAINS)
    domain = _DOMAINS[domain_name]
    if task_name not in domain.SUITE:
        raise UnknownNameError(f"task of domain {domain_name!r}", task_name, domain.SUITE)
    return domain.SUITE[task_name](task_kwargs=task_kwargs, environment_kwargs=environment_kwargs)


__all__ = ["ALL_TASKS", "TASKS_BY_DOMAIN", "load"]

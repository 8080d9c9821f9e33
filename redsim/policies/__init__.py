"""Viewpoint policies: the interface, the registry, baselines and learned policies."""

from redsim.policies.base import POLICIES, PolicyContext, ViewpointPolicy, make_policy, policy_names

__all__ = ["POLICIES", "PolicyContext", "ViewpointPolicy", "make_policy", "policy_names"]

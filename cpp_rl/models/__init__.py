"""The learned agent: SGCNN feature extractor and the shared-trunk SAC actor-critic."""

from cpp_rl.models.actor_critic import Agent, MapsBuilder, QNet, make_agent
from cpp_rl.models.sgcnn import SGCNN

__all__ = ["SGCNN", "Agent", "MapsBuilder", "QNet", "make_agent"]

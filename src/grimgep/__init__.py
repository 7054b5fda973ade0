"""grimgep: robust goal exploration (GRIMGEP) for visual deep reinforcement learning."""

from grimgep.envs import ENV_IDS, register_envs

register_envs()

__all__ = ["ENV_IDS", "register_envs"]
__version__ = "0.1.0"

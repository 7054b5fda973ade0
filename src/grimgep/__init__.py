"""grimgep: robust goal exploration (GRIMGEP) for visual deep reinforcement learning."""

from grimgep.perf import bound_kernel_caches

bound_kernel_caches()  # before any convolution runs in this process (see grimgep.perf)

from grimgep.envs import ENV_IDS, register_envs  # noqa: E402

register_envs()

__all__ = ["ENV_IDS", "register_envs"]
__version__ = "0.1.0"

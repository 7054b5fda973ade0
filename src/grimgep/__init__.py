"""grimgep: robust goal exploration (GRIMGEP) for visual deep reinforcement learning."""

from importlib import metadata as _metadata

from grimgep.perf import bound_kernel_caches

bound_kernel_caches()  # before any convolution runs in this process (see grimgep.perf)

from grimgep.envs import ENV_IDS, register_envs  # noqa: E402

register_envs()

__all__ = ["ENV_IDS", "register_envs"]
try:  # the installed distribution's version: one number, in pyproject.toml
    __version__ = _metadata.version("grimgep")
except _metadata.PackageNotFoundError:  # sources on sys.path without an install
    __version__ = "unknown"

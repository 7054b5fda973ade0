"""GRIMGEP: clustering of stored states, absolute learning progress per cluster, the cluster
bandit, and :class:`~grimgep.grim.wrapper.Grimgep`, a goal sampler wrapping any other."""

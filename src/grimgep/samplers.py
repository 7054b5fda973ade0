"""Goal samplers of the underlying IMGEPs: a priority over the stored states.

One priority serves three uses (Skew-Fit / RIG): exploration goals, HER replacement goals and
the reward VAE's training batches. A sampler follows :class:`GoalSampler`; the loop builds one
from :data:`SAMPLERS` by name. To add your own, write a class with the three methods (and
``state_dict`` / ``load_state_dict`` for checkpoints) and register it::

    from grimgep import samplers

    class NewestFirst:
        def __init__(self, cfg, capacity):
            self.age = np.zeros(capacity)
            self.t = 0
        def add_states(self, flat_idx, images):
            self.t += 1
            self.age[flat_idx] = self.t
        def refresh(self, ctx):
            pass
        def priorities(self, n_states):
            return self.age[:n_states] ** 2
        def state_dict(self):
            return {"age": self.age, "t": self.t}
        def load_state_dict(self, d):
            self.age, self.t = d["age"], d["t"]

    samplers.SAMPLERS["newest"] = NewestFirst   # then --sampler.name newest

The math lives in pure, batched numpy functions below, tested against hand-computed values.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Protocol

import numpy as np
import torch

from grimgep import checks


GRIM_PREFIX = "grim-"


def split_grim(name: str) -> tuple[bool, str]:
    """``(wrapped in GRIMGEP?, underlying sampler name)``: ``grim-skewfit`` -> ``(True, "skewfit")``."""
    if name.startswith(GRIM_PREFIX):
        return True, name[len(GRIM_PREFIX):]
    return False, name


@dataclasses.dataclass
class SamplerConfig:
    """Which goal sampler, and its parameters."""

    name: str = "onlinerig"
    """`onlinerig` (uniform), `skewfit`, `countbased`, or a name added to `SAMPLERS`; prefix
    `grim-` (e.g. `grim-countbased`) wraps it in GRIMGEP."""
    alpha: float = -1.0
    """Exponent in [-1, 0] of Skew-Fit's density or CountBased's count (0 = uniform)."""
    start_skew_epoch: int = 10
    """Skew-Fit: epochs of uniform priorities before skewing starts."""
    skew_num_samples: int = 10
    """Skew-Fit: K latent samples per state in the importance-sampled log p(x)."""
    skew_estimator: str = "mean"
    """Skew-Fit: `mean` of the K log-weights (rlkit) or `logmeanexp` (IWAE)."""
    count_grid: int = 3
    """CountBased: images are downsized to count_grid x count_grid cells."""
    count_levels: int = 4
    """CountBased: each channel is quantised to this many values."""

    @property
    def grim(self) -> bool:
        """True when the name asks for GRIMGEP around the underlying sampler (`grim-<name>`)."""
        return split_grim(self.name)[0]

    @property
    def underlying(self) -> str:
        """The underlying sampler's name (`grim-skewfit` -> `skewfit`)."""
        return split_grim(self.name)[1]

    def validate(self) -> None:
        if self.underlying not in SAMPLERS:
            names = sorted(SAMPLERS) + [GRIM_PREFIX + k for k in sorted(SAMPLERS)]
            raise ValueError(f"unknown goal sampler {self.name!r}; choose one of {names} "
                             "or register yours in grimgep.samplers.SAMPLERS")
        if not -1.0 <= self.alpha <= 0.0:
            raise ValueError(f"sampler alpha must be in [-1, 0] (paper: -0.25, -0.5, -0.75, -1), got {self.alpha}")
        if self.skew_num_samples <= 0:
            raise ValueError("skew_num_samples must be > 0")
        if self.skew_estimator not in ("mean", "logmeanexp"):
            raise ValueError("skew_estimator must be 'mean' or 'logmeanexp'")
        if self.start_skew_epoch < 0:
            raise ValueError("start_skew_epoch must be >= 0")
        if self.count_grid <= 0 or not 2 <= self.count_levels <= 256:
            raise ValueError("count_grid must be > 0 and count_levels in [2, 256]")
        if self.count_levels ** (3 * self.count_grid**2) >= 2**63:
            raise ValueError("count_grid/count_levels give more cells than an int64 code holds; lower them")


@dataclasses.dataclass
class RefreshContext:
    """What a sampler may use when it recomputes its priorities (after VAE training)."""

    epoch: int
    images: np.ndarray  # (N, H, W, 3) uint8 view of the stored states
    vae: Any  # grimgep.vae.ConvVAE, the reward VAE
    device: torch.device
    generator: torch.Generator


class GoalSampler(Protocol):
    """A priority over the stored states (flat indices ``0 .. n_states - 1``)."""

    def add_states(self, flat_idx: np.ndarray, images: np.ndarray) -> None:
        """New states (n, H, W, 3) were written at ``flat_idx`` (n,), replacing what was there."""

    def refresh(self, ctx: RefreshContext) -> None:
        """Recompute priorities, e.g. with the freshly trained VAE."""

    def priorities(self, n_states: int) -> np.ndarray:
        """Non-negative weights (n_states,), not necessarily normalised."""

    def state_dict(self) -> dict: ...

    def load_state_dict(self, d: dict) -> None: ...


# ----------------------------------------------------------------------------- pure math


def normalise(weights: np.ndarray) -> np.ndarray:
    """Weights (N,) >= 0 -> probabilities (N,). Raises if they sum to zero."""
    w = checks.weights("goal priorities", weights)
    total = w.sum()
    if total <= 0:
        raise ValueError("goal priorities are all zero: nothing to sample")
    return w / total


def categorical_sample(probs: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """n indices drawn i.i.d. from ``probs`` (N,) (batched: one cumsum, one searchsorted)."""
    probs = checks.weights("probs", probs)
    cdf = np.cumsum(probs)  # its last entry is the total mass: no separate sum on this hot path
    if n < 0 or not len(probs) or cdf[-1] <= 0:
        raise ValueError(f"need n >= 0 (got {n}) and probs with positive mass (got {len(probs)} entries)")
    u = rng.random(n) * cdf[-1]
    return np.minimum(np.searchsorted(cdf, u, side="right"), len(probs) - 1)


def skew_weights(log_px: np.ndarray, alpha: float) -> np.ndarray:
    """Skew-Fit's p_skewed: ``p(x)^alpha`` normalised, from log-densities (N,)."""
    log_px = checks.vector("log_px", log_px)
    if np.any(np.isnan(log_px)) or np.any(log_px == np.inf):
        raise ValueError("log_px must hold no NaN or +inf (log-densities of the stored states)")
    la = alpha * log_px
    w = np.exp(la - la.max())  # shift-invariant after normalisation; avoids overflow
    return w / w.sum()


def count_codes(images: np.ndarray, grid: int = 3, levels: int = 4) -> np.ndarray:
    """Images (N, H, W, C) uint8 -> int64 codes (N,) of their downsized, quantised version.

    Each image is averaged over a ``grid x grid`` partition of its pixels (area downsizing;
    cell edges at ``round(k * H / grid)``), each channel quantised to ``levels`` values
    (``floor(mean * levels / 256)``), and the ``grid * grid * C`` digits read as a base-``levels``
    number.
    """
    n, h, w, c = images.shape
    rows = np.round(np.arange(grid) * h / grid).astype(int)
    cols = np.round(np.arange(grid) * w / grid).astype(int)
    x = images.astype(np.float64)
    sums = np.add.reduceat(np.add.reduceat(x, rows, axis=1), cols, axis=2)  # (N, grid, grid, C)
    sizes = np.diff(np.append(rows, h))[:, None] * np.diff(np.append(cols, w))[None, :]
    means = sums / sizes[None, :, :, None]
    digits = np.minimum((means * levels / 256.0).astype(np.int64), levels - 1).reshape(n, -1)
    powers = levels ** np.arange(digits.shape[1], dtype=np.int64)
    return digits @ powers


def count_priorities(counts: np.ndarray, alpha: float) -> np.ndarray:
    """CountBased priority ``count^alpha`` for counts (N,) >= 1."""
    c = checks.finite("counts", checks.vector("counts", counts))
    if np.any(c < 1):
        raise ValueError(f"counts must be >= 1 (every stored state counts itself), got min {c.min():g}")
    return c ** alpha


# ----------------------------------------------------------------------------- samplers


class OnlineRIG:
    """Uniform priorities over the stored states (RIG with online goals)."""

    def __init__(self, cfg: SamplerConfig, capacity: int):
        self.cfg, self.capacity = cfg, capacity

    def add_states(self, flat_idx: np.ndarray, images: np.ndarray) -> None:
        checks.new_states(flat_idx, images, self.capacity)

    def refresh(self, ctx: RefreshContext) -> None:
        pass

    def priorities(self, n_states: int) -> np.ndarray:
        return np.ones(n_states)

    def state_dict(self) -> dict:
        return {}

    def load_state_dict(self, d: dict) -> None:
        pass


class SkewFit:
    """Skew-Fit: priority ``p_vae(x)^alpha`` from an importance-sampled ``log p(x)``.

    Uniform until ``start_skew_epoch``; recomputed over every stored state on each refresh.
    """

    def __init__(self, cfg: SamplerConfig, capacity: int):
        self.cfg, self.capacity = cfg, capacity
        self.log_px = np.zeros(capacity)
        self.stale = np.ones(capacity, bool)  # states written since the last refresh
        self.active = False

    def add_states(self, flat_idx: np.ndarray, images: np.ndarray) -> None:
        flat_idx, _ = checks.new_states(flat_idx, images, self.capacity)
        self.stale[flat_idx] = True

    def refresh(self, ctx: RefreshContext) -> None:
        self.active = ctx.epoch >= self.cfg.start_skew_epoch
        if not self.active:
            return
        n = len(ctx.images)
        self.log_px[:n] = ctx.vae.log_px(
            ctx.images, ctx.device, ctx.generator, self.cfg.skew_num_samples, self.cfg.skew_estimator
        )
        self.stale[:n] = False

    def priorities(self, n_states: int) -> np.ndarray:
        if not self.active:
            return np.ones(n_states)
        lp = self.log_px[:n_states].copy()
        stale = self.stale[:n_states]
        if stale.any():  # states added after the last refresh: give them the mean density
            lp[stale] = lp[~stale].mean() if (~stale).any() else 0.0
        return skew_weights(lp, self.cfg.alpha)

    def state_dict(self) -> dict:
        return {"log_px": self.log_px, "stale": self.stale, "active": self.active}

    def load_state_dict(self, d: dict) -> None:
        self.log_px, self.stale, self.active = d["log_px"], d["stale"], bool(d["active"])


class CountBased:
    """CountBased (Go-Explore cells): priority ``count(quantise(downsize(x)))^alpha``.

    Counts run over every state ever added, including those the buffer has since dropped.
    """

    def __init__(self, cfg: SamplerConfig, capacity: int):
        self.cfg, self.capacity = cfg, capacity
        self.codes = np.zeros(capacity, np.int64)  # code of the state in each buffer slot
        self.keys = np.zeros(0, np.int64)  # sorted distinct codes seen so far
        self.counts = np.zeros(0, np.int64)  # counts[i]: times keys[i] was seen

    def add_states(self, flat_idx: np.ndarray, images: np.ndarray) -> None:
        flat_idx, images = checks.new_states(flat_idx, images, self.capacity)
        codes = count_codes(images, self.cfg.count_grid, self.cfg.count_levels)
        self.codes[flat_idx] = codes
        new_keys, new_counts = np.unique(codes, return_counts=True)
        keys = np.union1d(self.keys, new_keys)
        counts = np.zeros(len(keys), np.int64)
        counts[np.searchsorted(keys, self.keys)] += self.counts
        counts[np.searchsorted(keys, new_keys)] += new_counts
        self.keys, self.counts = keys, counts

    def refresh(self, ctx: RefreshContext) -> None:
        pass

    def state_counts(self, n_states: int) -> np.ndarray:
        """Count of each stored state's cell (n_states,)."""
        return self.counts[np.searchsorted(self.keys, self.codes[:n_states])]

    def priorities(self, n_states: int) -> np.ndarray:
        return count_priorities(self.state_counts(n_states), self.cfg.alpha)

    def state_dict(self) -> dict:
        return {"codes": self.codes, "keys": self.keys, "counts": self.counts}

    def load_state_dict(self, d: dict) -> None:
        self.codes, self.keys, self.counts = d["codes"], d["keys"], d["counts"]


#: Name -> class table the loop builds samplers from.
SAMPLERS: dict[str, type] = {"onlinerig": OnlineRIG, "skewfit": SkewFit, "countbased": CountBased}


def make_sampler(cfg: SamplerConfig, capacity: int) -> GoalSampler:
    cfg.validate()
    return SAMPLERS[cfg.underlying](cfg, capacity)

"""The time a run has left, from what each phase of its epochs has cost so far.

Epochs of one run differ in cost by design: the reward VAE trains 10x more batches in its early
epochs than later (Skew-Fit's schedule), evaluation runs every ``eval_every`` epochs only. An
ETA from the mean seconds per epoch (tqdm's) is then wrong from the first epoch on. This one
keeps, per phase, the seconds spent and the units of work done (VAE batches, SAC updates,
evaluations, epochs), and prices the units still to come, which the config knows in advance.
"""

from __future__ import annotations

import dataclasses

from grimgep.training.config import TrainConfig
from grimgep.training.epoch import PhaseTimes

#: Unit of work -> the :class:`PhaseTimes` fields it is charged with (the rest of an epoch is per epoch).
PHASE_FIELDS = {
    "vae": ("vae", "refresh"),
    "sac": ("sac",),
    "eval": ("eval",),
    "epoch": ("rollout", "sampler", "log"),
}


@dataclasses.dataclass
class PhaseCost:
    seconds: float = 0.0
    units: int = 0

    def per_unit(self) -> float | None:
        return self.seconds / self.units if self.units else None


class EpochEta:
    """Seconds left of a run of ``cfg.epochs`` epochs, priced phase by phase (:meth:`observe` each
    epoch's :class:`~grimgep.training.epoch.PhaseTimes`, then :meth:`seconds_left`)."""

    def __init__(self, cfg: TrainConfig):
        self.cfg = cfg
        self.cost = {phase: PhaseCost() for phase in PHASE_FIELDS}

    def units(self, epoch: int) -> dict[str, int]:
        """Units of work of epoch ``epoch`` (1-based), known from the config alone."""
        due = epoch % self.cfg.eval_every == 0 or epoch == self.cfg.epochs
        return {
            "vae": self.cfg.vae_schedule.batches(epoch),
            "sac": self.cfg.sac_updates_per_epoch,
            "eval": int(due),
            "epoch": 1,
        }

    def observe(self, epoch: int, times: PhaseTimes) -> None:
        """Epoch ``epoch``'s seconds of each phase, charged to its units."""
        for phase, n in self.units(epoch).items():
            cost = self.cost[phase]
            cost.seconds += sum(getattr(times, f) for f in PHASE_FIELDS[phase])
            cost.units += n

    def seconds_left(self, epochs_done: int) -> float | None:
        """Estimated seconds of epochs ``epochs_done + 1 .. cfg.epochs``; None before any epoch was
        observed. A phase not seen yet (no evaluation so far) is priced at 0."""
        if self.cost["epoch"].units == 0:
            return None
        left = 0.0
        for epoch in range(epochs_done + 1, self.cfg.epochs + 1):
            for phase, n in self.units(epoch).items():
                left += n * (self.cost[phase].per_unit() or 0.0)
        return left


def clock(seconds: float) -> str:
    """``3725`` -> ``"1:02:05"``; ``125`` -> ``"02:05"`` (tqdm's style)."""
    s = int(round(seconds))
    h, rest = divmod(s, 3600)
    return f"{h}:{rest // 60:02d}:{rest % 60:02d}" if h else f"{rest // 60:02d}:{rest % 60:02d}"

"""Argument checks of the library's numeric API: each names the argument and what it must be.

Cheap (one vectorised pass per array), called where input enters the sampling math, so a
shape mismatch or a NaN is reported where it was passed, not as a wrong sample later.
"""

from __future__ import annotations

import numpy as np


def vector(name: str, x, *, length: int | None = None, dtype=np.float64) -> np.ndarray:
    """``x`` as a 1-D array (of ``length`` entries when given)."""
    try:
        a = np.asarray(x, dtype=dtype)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be an array of numbers, got {type(x).__name__}") from None
    if a.ndim != 1:
        raise ValueError(f"{name} must be 1-D, got shape {a.shape}")
    if length is not None and len(a) != length:
        raise ValueError(f"{name} has {len(a)} entries, expected {length}")
    return a


def finite(name: str, a: np.ndarray) -> np.ndarray:
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite; it holds {int(np.sum(~np.isfinite(a)))} NaN or infinite entries")
    return a


def weights(name: str, x, *, length: int | None = None) -> np.ndarray:
    """Finite, non-negative 1-D weights."""
    a = finite(name, vector(name, x, length=length))
    if np.any(a < 0):
        raise ValueError(f"{name} must be >= 0; it holds {int(np.sum(a < 0))} negative entries (min {a.min():g})")
    return a


def indices(name: str, x, upper: int, *, length: int | None = None) -> np.ndarray:
    """Integer 1-D indices in ``[0, upper)``."""
    a = vector(name, x, length=length, dtype=None)
    if len(a) and not np.issubdtype(a.dtype, np.integer):
        raise ValueError(f"{name} must hold integers, got dtype {a.dtype}")
    a = a.astype(np.int64)
    if len(a) and (a.min() < 0 or a.max() >= upper):
        raise ValueError(f"{name} must lie in [0, {upper}), got values from {a.min()} to {a.max()}")
    return a


def held(who: str, n_states: int, n_stored: int) -> None:
    """A request for the first ``n_states`` stored states of a sampler holding ``n_stored``: more
    than it holds is an error, never a shorter answer."""
    if not 0 <= n_states <= n_stored:
        raise ValueError(
            f"{who} was asked for {n_states} states but holds {n_stored} (stored states are the flat "
            f"indices 0 .. {n_stored - 1}); ask for at most {n_stored}, or add the states first"
        )


def new_states(flat_idx, images, capacity: int) -> tuple[np.ndarray, np.ndarray]:
    """A sampler's ``add_states`` input: flat indices (n,) in [0, capacity) and n uint8 images (n, H, W, C)."""
    images = np.asarray(images)
    if images.ndim != 4 or images.dtype != np.uint8:
        raise ValueError(f"images must be uint8 (n, H, W, C), got {images.dtype} of shape {images.shape}")
    idx = indices("flat_idx", flat_idx, capacity, length=len(images))
    return idx, images


def choice(kind: type, value, name: str):
    """``value`` as a member of the enum ``kind`` (a member, or its string), else ``ValueError``
    "``name`` must be one of [...], got ..." (a closed choice, typed once at the boundary)."""
    try:
        return kind(value)
    except ValueError:
        raise ValueError(f"{name} must be one of {[m.value for m in kind]}, got {value!r}") from None

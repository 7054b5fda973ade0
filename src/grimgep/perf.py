"""Process-level performance settings used by grimgep's entry points (training, benchmarks)."""

from __future__ import annotations

import ctypes
import ctypes.util
import enum
import functools
import time

# glibc mallopt parameters (malloc.h)
_M_TRIM_THRESHOLD, _M_TOP_PAD, _M_MMAP_THRESHOLD = -1, -2, -3


@functools.cache
def tune_malloc(mmap_threshold: int = 32 << 20, trim_threshold: int = 1 << 30, top_pad: int = 64 << 20) -> bool:
    """Keep freed tensor memory in the process instead of returning it to the OS.

    Training allocates and frees the same multi-megabyte activation and gradient buffers at
    every gradient step. With glibc's defaults, many of them are ``mmap``-ed or trimmed away
    on ``free`` and page-faulted back on the next step, which made the SAC step time vary by
    up to a third here. This raises glibc's mmap and trim thresholds (a peak-sized heap stays
    resident). It is process-wide; called once by ``grimgep train``/``sweep`` workers and the
    benchmarks, for every implementation they compare. Returns False (and changes nothing)
    where the C library is not glibc.
    """
    name = ctypes.util.find_library("c")
    try:
        libc = ctypes.CDLL(name or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes, mallopt.restype = [ctypes.c_int, ctypes.c_int], ctypes.c_int
    ok = mallopt(_M_MMAP_THRESHOLD, mmap_threshold) == 1
    ok &= mallopt(_M_TRIM_THRESHOLD, trim_threshold) == 1
    ok &= mallopt(_M_TOP_PAD, top_pad) == 1
    return bool(ok)


class Precision(enum.StrEnum):
    """Arithmetic of the networks' matrix products (``--precision``).

    ``fp32``: everything in float32. ``bf16``: mixed precision, matrix products of the
    hidden layers in bfloat16 (float32 accumulation), everything else in float32 (see
    :mod:`grimgep.imgep.sac`). ``auto``: ``bf16`` where the device has fast bfloat16 matrix
    units (:func:`has_fast_bf16`), ``fp32`` elsewhere; resolved once, when a run starts.
    """

    fp32 = "fp32"
    bf16 = "bf16"
    auto = "auto"


def cpu_flags() -> set[str]:
    """The CPU feature flags of ``/proc/cpuinfo`` (empty where there is no such file)."""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("flags"):
                    return set(line.split(":", 1)[1].split())
    except OSError:
        pass
    return set()


def has_fast_bf16(device: str) -> tuple[bool, str]:
    """``(fast, why)``: whether ``device`` multiplies bfloat16 matrices much faster than float32.

    CUDA: compute capability 8.0 or newer (tensor cores with bf16). CPU: Intel AMX with bf16
    tiles (``amx_bf16`` in ``/proc/cpuinfo``, and the kernel granting the tile state), which
    oneDNN uses for bf16 GEMMs; AVX-512 BF16 alone is not counted (about 2x on paper, not
    measured here). ``why`` says what was found, for the run's log.
    """
    import torch

    dev = torch.device(device)
    if dev.type == "cuda":
        major, minor = torch.cuda.get_device_capability(dev)
        return major >= 8, f"CUDA compute capability {major}.{minor}"
    if dev.type != "cpu":
        return False, f"device type {dev.type!r} (no bf16 check)"
    if "amx_bf16" not in cpu_flags():
        return False, "this CPU has no AMX-BF16"
    if not amx_granted():
        return False, "this CPU has AMX-BF16 but the kernel refused the tile state"
    return True, "this CPU has AMX-BF16"


def amx_granted() -> bool:
    """Whether the kernel lets this process use AMX tiles (torch asks it once; True where torch cannot tell)."""
    import torch

    init = getattr(torch._C._cpu, "_init_amx", None)
    return init is None or bool(init())


def resolve_precision(precision: str | Precision, device: str) -> tuple[Precision, str]:
    """``auto`` -> ``bf16`` or ``fp32`` for ``device``; ``(precision, why)`` for the log."""
    p = Precision(precision)
    if p is not Precision.auto:
        return p, "as asked"
    fast, why = has_fast_bf16(device)
    return (Precision.bf16 if fast else Precision.fp32), f"auto: {why}"


def torch_dtype(precision: str | Precision):
    """The compute dtype of a resolved precision (``fp32`` -> ``torch.float32``, ``bf16`` -> ``torch.bfloat16``)."""
    import torch

    p = Precision(precision)
    if p is Precision.auto:
        raise ValueError("precision 'auto' must be resolved first: call grimgep.perf.resolve_precision(p, device)")
    return torch.bfloat16 if p is Precision.bf16 else torch.float32


#: Entries kept by each of the two per-shape kernel caches on CPU (both default to 1024).
KERNEL_CACHE_ENTRIES = 64

#: The environment variables that size them: oneDNN's primitive cache, and the operator cache
#: of ideep (PyTorch's oneDNN bridge, used by every CPU convolution).
KERNEL_CACHE_VARIABLES = ("ONEDNN_PRIMITIVE_CACHE_CAPACITY", "LRU_CACHE_CAPACITY")


def bound_kernel_caches(entries: int = KERNEL_CACHE_ENTRIES) -> dict[str, str]:
    """Cap the CPU kernel caches that grow with every new input shape; returns the settings in force.

    PyTorch's CPU convolutions keep a compiled oneDNN primitive, in two caches of 1024 entries
    each, for every input shape they meet, at about 1.5 to 4 MB per entry here. A loop whose
    batch sizes change every epoch (GRIMGEP re-encodes its whole, growing, performance history
    each epoch) fills them with one-off shapes: encoding 2, 4, ..., 1,398 images in turn grew
    this process by 3.65 GB; with both caps at 64, by 0.52 GB (``benchmarks/soak.py --cause``;
    an entry's size grows with its batch, so a cap by entries bounds, but does not fix, the
    bytes), and a `tiny` GRIM run stays flat (``benchmarks/soak.py``). Results are unchanged (a cache holds primitives,
    not numbers; same-numbers check). Each cap is set only where the user has not set it, and
    must be set before the process's first convolution: ``import grimgep`` does it.
    """
    import os

    for var in KERNEL_CACHE_VARIABLES:
        os.environ.setdefault(var, str(entries))
    return {var: os.environ[var] for var in KERNEL_CACHE_VARIABLES}


class Laps:
    """Seconds between successive :meth:`lap` calls (the first from construction); a named lap is
    also kept in :attr:`timings` (seeded with ``timings``)."""

    def __init__(self, timings: dict[str, float] | None = None):
        self.timings, self.last = dict(timings or {}), time.perf_counter()

    def lap(self, name: str | None = None) -> float:
        now = time.perf_counter()
        seconds, self.last = now - self.last, now
        if name is not None:
            self.timings[name] = seconds
        return seconds

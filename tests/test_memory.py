"""Memory that must not grow with the epochs: CPU kernel caches and what GRIMGEP holds."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest
import torch

from grimgep.grim.config import ClusteringConfig, GrimConfig
from grimgep.grim.wrapper import Grimgep
from grimgep.imgep.config import SamplerConfig, clustering_vae_config
from grimgep.imgep.samplers import EpochOutcome, GoalSpace, OnlineRIG
from grimgep.perf import KERNEL_CACHE_ENTRIES, KERNEL_CACHE_VARIABLES

#: Encodes 1, 2, ..., 400 frames in turn (a new batch shape each call, as GRIMGEP's growing
#: history gives) and prints how much the process grew from the 100th call to the last.
GROWING_BATCHES = """
import os
import grimgep  # caps the kernel caches
import numpy as np, torch
from grimgep.imgep.vae import ConvVAE, reward_vae_config
def rss_mb():
    with open(f"/proc/{os.getpid()}/status") as f:
        return next(int(l.split()[1]) / 1024 for l in f if l.startswith("VmRSS"))
torch.set_num_threads(1)
vae = ConvVAE(reward_vae_config()).eval()
imgs = np.random.default_rng(0).integers(0, 255, (400, 48, 48, 3), dtype=np.uint8)
for n in range(1, 401):
    vae.latent_means(imgs[:n], torch.device("cpu"))
    if n == 100:
        start = rss_mb()
print(rss_mb() - start)
"""


def _run(code: str, **env: str) -> str:
    clean = {k: v for k, v in os.environ.items() if k not in KERNEL_CACHE_VARIABLES}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env={**clean, **env}, check=True)
    return out.stdout.strip()


def test_import_caps_the_kernel_caches_unless_the_user_set_them():
    code = "import os, grimgep; print([os.environ[v] for v in grimgep.perf.KERNEL_CACHE_VARIABLES])"
    assert _run(code) == str([str(KERNEL_CACHE_ENTRIES)] * 2)
    assert _run(code, LRU_CACHE_CAPACITY="7") == str(["64", "7"])


@pytest.mark.integration
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_new_batch_shapes_do_not_grow_the_process():
    """300 new batch shapes: under 300 MB of growth with the caps (measured 97), and the same
    loop with the libraries' default caches (1024 entries each) grows far more (measured 793)."""
    capped = float(_run(GROWING_BATCHES))
    default = float(_run(GROWING_BATCHES, **dict.fromkeys(KERNEL_CACHE_VARIABLES, "1024")))
    assert capped < 300, capped
    assert default > 500, default  # the check can fail: without the caps it does


def _held_bytes(obj, seen: dict | None = None) -> int:
    """Bytes of the numpy arrays and torch tensors reachable from ``obj`` (each buffer once).

    ``seen`` maps the ids visited to their objects, which keeps temporaries (a state dict)
    alive so that no later object can reuse an id.
    """
    seen = {} if seen is None else seen
    if id(obj) in seen:
        return 0
    seen[id(obj)] = obj
    if isinstance(obj, np.ndarray):
        base = obj if obj.base is None else obj.base
        if base is not obj:
            if id(base) in seen:
                return 0
            seen[id(base)] = base
        return base.nbytes
    if isinstance(obj, torch.Tensor):
        st = obj.untyped_storage()
        key = ("storage", st.data_ptr())
        if key in seen:
            return 0
        seen[key] = st
        return st.nbytes()
    if isinstance(obj, dict):
        return sum(_held_bytes(v, seen) for v in obj.values())
    if isinstance(obj, (list, tuple, set)):
        return sum(_held_bytes(v, seen) for v in obj)
    if isinstance(obj, torch.nn.Module):
        return sum(_held_bytes(t, seen) for t in (*obj.parameters(), *obj.buffers()))
    if isinstance(obj, torch.optim.Optimizer):
        return _held_bytes(obj.state_dict()["state"], seen)
    if hasattr(obj, "__dict__") and type(obj).__module__.startswith(("grimgep", "sklearn")):
        return _held_bytes(vars(obj), seen)
    return 0


@pytest.mark.integration
def test_grimgep_holds_nothing_per_epoch_beyond_its_history():
    """60 epochs of GRIMGEP's loop on a fixed buffer: what it holds grows by its performance
    history only (goal and last-state images of every attempted goal, their epochs)."""
    cfg = GrimConfig(
        clustering=ClusteringConfig(
            vae=clustering_vae_config(), vae_batches_per_epoch=1, aic_candidates=(1, 2), fit_max_states=100
        )
    )
    n, goals = 200, 3
    space = GoalSpace(n, np.ones(n, bool), start_exploration=2)
    g = Grimgep(OnlineRIG(SamplerConfig(), space), cfg, space, image_shape=(48, 48, 3), seed=0)
    rng = np.random.default_rng(0)
    images = rng.integers(0, 255, (n, 48, 48, 3), dtype=np.uint8)
    g.add_states(np.arange(n), images)

    def encode(x: np.ndarray) -> np.ndarray:
        return x.reshape(len(x), -1)[:, :4].astype(np.float32)

    held = {}
    for epoch in range(60):
        g.begin_epoch(epoch)
        idx = g.sample_goals(goals, rng)
        g.sample(16, rng)  # HER and VAE draws
        last = images[rng.integers(n, size=goals)]
        g.end_epoch(EpochOutcome(epoch, idx, images[idx], last, images, encode, rng))
        if epoch + 1 in (20, 60):
            h = g.history
            history = h.goals.nbytes + h.lasts.nbytes + h.epochs.nbytes  # allocated capacity
            held[epoch + 1] = (_held_bytes(g), history)
    (total20, hist20), (total60, hist60) = held[20], held[60]
    assert hist60 > hist20  # the history did grow: 3 pairs per epoch
    # everything else GRIMGEP holds (labels, sizes, GMM, clustering VAE and its optimiser) is the same size
    assert abs((total60 - hist60) - (total20 - hist20)) <= 4096, (total20 - hist20, total60 - hist60)

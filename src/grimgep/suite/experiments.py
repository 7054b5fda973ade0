"""The paper's experiments as named presets: which methods, on which env, how many seeds.

An :class:`Experiment` is a grid of :class:`Method` x seeds over one base
:class:`~grimgep.training.config.TrainConfig`. ``grimgep sweep <name>`` runs the grid; ``grimgep
plot`` / ``grimgep table`` compare each method with its *reference* (a GRIM method with
its unwrapped counterpart, GRIM-UNI with GRIM-LP, the fair start with the paper's rule), which
is derived from the run configs alone by :func:`method_of`, so analysis never needs more than the run folders.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable

from grimgep.grim.config import AlpEstimator, ClusteringConfig, ClusterSampling, FitSample, GrimConfig, HistoryReading
from grimgep.imgep.config import SAMPLER_LABELS
from grimgep.perf import Precision
from grimgep.training import config as config_mod
from grimgep.training.config import GRIM_PREFIX, SamplerName, TrainConfig

#: Display names of the underlying samplers.
SAMPLER_NAMES = SAMPLER_LABELS  # the labels of the built-in samplers (one table: grimgep.imgep.config)


@dataclasses.dataclass(frozen=True)
class Method:
    """One goal-sampling method of an experiment (everything but the seed)."""

    sampler: str
    """Sampler name, e.g. `skewfit` or `grim-countbased`."""
    alpha: float = -1.0
    """Exponent of Skew-Fit / CountBased (ignored by OnlineRIG)."""
    cluster_sampling: ClusterSampling = ClusterSampling.lp
    """GRIMGEP's cluster bandit: `lp` (ALP) or `uni` (GRIM-UNI ablation)."""
    alp_estimator: AlpEstimator = AlpEstimator.paper
    """GRIMGEP's ALP: the paper's, or `denoised` (less its noise estimate, floored at 0)."""
    fair_start: int = 0
    """GRIMGEP's fair start for new clusters (``GrimConfig.fair_start_goals``); 0: the paper's rule."""
    probe: bool = False
    """The learnability probe's oracle exploration goals (``TrainConfig.probe``): a ceiling beside the
    methods, never one of them. Its runs keep their sampler's folder key."""
    oracle_lean: float = 0.0
    """A diagnostic, never a method (``TrainConfig.oracle_lean``): this share of GRIMGEP's cluster draws
    goes to the cluster holding the most stored states outside the start room, by ground truth."""
    novelty_fit_k: int = 0
    """Beyond the paper: GRIMGEP's clustering fitted on a novelty-weighted sample
    (``ClusteringConfig.fit_sample`` `novelty`) with this many components; 0: the run's clustering."""
    name: SamplerName = dataclasses.field(init=False, compare=False, repr=False)
    """``sampler`` parsed once, at construction."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "name", SamplerName.parse(self.sampler))
        object.__setattr__(self, "cluster_sampling", ClusterSampling(self.cluster_sampling))
        object.__setattr__(self, "alp_estimator", AlpEstimator(self.alp_estimator))
        if self.alp_estimator is not AlpEstimator.paper and not (
            self.grim and self.cluster_sampling is ClusterSampling.lp
        ):
            raise ValueError(f"alp_estimator {self.alp_estimator} needs a GRIM-LP method, not {self.sampler!r}")
        if self.fair_start and not (self.grim and self.cluster_sampling is ClusterSampling.lp):
            raise ValueError(f"fair_start {self.fair_start} needs a GRIM-LP method, not {self.sampler!r}")
        if self.oracle_lean and not self.grim:
            raise ValueError(f"oracle_lean {self.oracle_lean} needs a GRIM method, not {self.sampler!r}")
        if self.novelty_fit_k and not self.grim:
            raise ValueError(f"novelty_fit_k {self.novelty_fit_k} needs a GRIM method, not {self.sampler!r}")

    @property
    def grim(self) -> bool:
        return self.name.grim

    @property
    def underlying(self) -> str:
        return self.name.underlying

    @property
    def label(self) -> str:
        """Display name: ``GRIM-Skew-Fit (α=-0.25)``, ``GRIM-UNI-CountBased (α=-1)``, ``OnlineRIG``."""
        name = SAMPLER_NAMES.get(self.underlying, self.underlying)
        if self.grim:
            name = ("GRIM-UNI-" if self.cluster_sampling is ClusterSampling.uni else "GRIM-") + name
        if self.underlying != "onlinerig":
            name += f" (α={self.alpha:g})"
        if self.alp_estimator is AlpEstimator.denoised:
            name += ", noise-aware ALP"
        if self.fair_start:
            name += f", fair start ({self.fair_start})"
        if self.probe:
            name += ", oracle goals (probe)"
        if self.oracle_lean:
            name += f", {self.oracle_lean:.0%} of draws to the most-outside cluster (oracle lean)"
        if self.novelty_fit_k:
            name += f", novelty-weighted fit, k = {self.novelty_fit_k}"
        return name

    @property
    def key(self) -> str:
        """Folder-safe name: ``grim-skewfit-a0.25``, ``grim-uni-countbased-a1``, ``onlinerig``."""
        key = (
            self.sampler
            if self.cluster_sampling is ClusterSampling.lp or not self.grim
            else f"grim-uni-{self.underlying}"
        )
        if self.underlying != "onlinerig":
            key += f"-a{abs(self.alpha):g}"
        if self.alp_estimator is AlpEstimator.denoised:
            key += "-denoised"
        if self.fair_start:
            key += f"-fair{self.fair_start}"
        if self.oracle_lean:
            key += f"-lean{self.oracle_lean:g}"
        if self.novelty_fit_k:
            key += f"-nov{self.novelty_fit_k}"
        return key

    @property
    def row_key(self) -> str:
        """The method in per-run rows: :attr:`key`, marked for a probe, whose runs keep their sampler's key."""
        return f"{self.key} (probe)" if self.probe else self.key

    @property
    def baseline(self) -> Method | None:
        """The unwrapped sampler a GRIM method runs around (Table 1's comparison), else none."""
        return Method(self.underlying, self.alpha) if self.grim else None

    @property
    def reference(self) -> Method | None:
        """The method this one is tested against: GRIM -> unwrapped, GRIM-UNI -> GRIM-LP, the fair start
        -> the same GRIM method under the paper's rule (what part of it moves exploration), else none."""
        if not self.grim:
            return None
        if self.oracle_lean:
            return dataclasses.replace(self, oracle_lean=0.0)
        if self.novelty_fit_k:
            return dataclasses.replace(self, novelty_fit_k=0)
        if self.fair_start:
            return dataclasses.replace(self, fair_start=0)
        if self.cluster_sampling is ClusterSampling.uni:
            return Method(self.sampler, self.alpha, ClusterSampling.lp)
        return self.baseline

    def apply(self, cfg: TrainConfig) -> TrainConfig:
        sampler = dataclasses.replace(cfg.sampler, name=self.sampler, alpha=self.alpha)
        grim = dataclasses.replace(cfg.grim, alp_estimator=self.alp_estimator, fair_start_goals=self.fair_start)
        if self.novelty_fit_k:
            clustering = dataclasses.replace(
                grim.clustering, fit_sample=FitSample.novelty, n_clusters=self.novelty_fit_k
            )
            grim = dataclasses.replace(grim, clustering=clustering)
        return dataclasses.replace(
            cfg,
            sampler=sampler,
            cluster_sampling=self.cluster_sampling,
            grim=grim,
            probe=self.probe,
            oracle_lean=self.oracle_lean,
        )


def method_of(cfg: TrainConfig) -> Method:
    """The :class:`Method` a run's config belongs to (OnlineRIG's alpha is irrelevant: -1)."""
    name = SamplerName.parse(cfg.sampler.name)
    alpha = -1.0 if name.underlying == "onlinerig" else float(cfg.sampler.alpha)
    mode = ClusterSampling(cfg.cluster_sampling) if name.grim else ClusterSampling.lp
    lp = name.grim and mode is ClusterSampling.lp
    estimator = AlpEstimator(cfg.grim.alp_estimator) if lp else AlpEstimator.paper
    fair = int(cfg.grim.fair_start_goals) if lp else 0
    lean = float(cfg.oracle_lean) if name.grim else 0.0
    clustering = cfg.grim.clustering
    novelty_k = int(clustering.n_clusters) if name.grim and FitSample(clustering.fit_sample) is FitSample.novelty else 0
    return Method(cfg.sampler.name, alpha, mode, estimator, fair, bool(cfg.probe), lean, novelty_k)


@dataclasses.dataclass(frozen=True)
class Experiment:
    """A named grid of methods x seeds on one base config."""

    name: str
    description: str
    base: Callable[[], TrainConfig]
    methods: tuple[Method, ...]
    seeds: int

    def runs(
        self, seeds: int | None = None, epochs: int | None = None, methods: tuple[str, ...] = ()
    ) -> list[tuple[Method, int, TrainConfig]]:
        """``(method, seed, config)`` of every run, seed by seed; ``seeds`` / ``epochs`` override the
        preset's; ``methods``: only the methods of these folder keys (e.g. ``countbased-a1``)."""
        keys = [m.key for m in self.methods]
        unknown = [k for k in methods if k not in keys]
        if unknown:
            raise ValueError(f"{self.name} has no method {unknown[0]!r} (--methods); its methods are {keys}")
        chosen = [m for m in self.methods if not methods or m.key in methods]
        n_seeds = self.seeds if seeds is None else seeds
        if n_seeds <= 0:
            raise ValueError(f"--seeds must be > 0, got {n_seeds}")
        if epochs is not None and epochs <= 0:
            raise ValueError(f"--epochs must be > 0, got {epochs}")
        out = []
        # seed-major: a sweep stopped part-way holds the same seeds of every method
        for seed in range(n_seeds):
            for m in chosen:
                cfg = dataclasses.replace(m.apply(self.base()), seed=seed)
                if epochs is not None:
                    cfg = dataclasses.replace(cfg, epochs=epochs)
                cfg.validate()
                out.append((m, seed, cfg))
        return out


def explore3d_paper() -> TrainConfig:
    """The paper's Explore3D config: RIG/Skew-Fit values, pretrained-backbone clustering with k = 25."""
    return TrainConfig(
        env_id="grimgep/Explore3D-v1",
        test_sets=("objects",),
        grim=GrimConfig(clustering=ClusteringConfig(embedder="pretrained", n_clusters=25)),
    )


def playground_paper() -> TrainConfig:
    """The paper's PlaygroundRGB config: clustering VAE, GMM k chosen by AIC over 1, 3, ..., 19."""
    return config_mod.paper()


def archived_reading(cfg: TrainConfig) -> TrainConfig:
    """``cfg`` with GRIMGEP's history in the `attempts` reading (``GrimConfig.history_reading``): the
    reading the archived runs of the experiments built on it ran with, so that re-running one of them
    reproduces its archive. New GRIMGEP runs default to the `calendar` reading, the paper's."""
    return dataclasses.replace(cfg, grim=dataclasses.replace(cfg.grim, history_reading=HistoryReading.attempts))


def playground_quick_2d() -> TrainConfig:
    """`quick` on PlaygroundRGB, shortened for a 2-core CPU sweep (one torch thread per run).

    40 epochs, exploration (and skewing) from epoch 5, a 10,000-state buffer, evaluation every
    10 epochs, and Skew-Fit's log p(x) from 4 latent samples instead of 10: Skew-Fit's
    priority refresh over the whole buffer otherwise dominates the epoch on one core.
    """
    cfg = archived_reading(config_mod.quick())
    return dataclasses.replace(
        cfg,
        epochs=40,
        start_exploration=5,
        eval_every=10,
        buffer_capacity=10_000,
        torch_threads=1,
        sampler=dataclasses.replace(cfg.sampler, start_skew_epoch=5, skew_num_samples=4),
    )


def playground_repro_2d() -> TrainConfig:
    """PlaygroundRGB-v1 reduced so that 6 seeds of 4 methods run in about 150 minutes on 2 cores.

    The `quick` config (200 SAC updates of batch 256; the rlkit VAE objective at the betas
    measured to keep the latents informative, ``studies/vae_beta_probe.py``) for 32 epochs,
    exploration and skewing from epoch 5, a 10,000-state buffer, evaluation every 5 epochs,
    Skew-Fit's log p(x) from 4 latent samples, and the VAE trained (and everything refreshed)
    every 3rd epoch from epoch 10 (``benchmarks/bench_sampler_epochs.py`` sized it).
    """
    cfg = archived_reading(config_mod.quick())
    return dataclasses.replace(
        cfg,
        epochs=32,
        start_exploration=5,
        eval_every=5,
        buffer_capacity=10_000,
        torch_threads=1,
        sampler=dataclasses.replace(cfg.sampler, start_skew_epoch=5, skew_num_samples=4),
        # from epoch 10 the reward VAE trains 75 batches every 3rd epoch (the same 25 batches per
        # epoch as `quick`), and latents and Skew-Fit's log p(x) are refreshed after each training,
        # as rlkit does in its late phase: the refresh over the whole buffer dominated Skew-Fit's epoch
        vae_schedule=dataclasses.replace(cfg.vae_schedule, mid=75, mid_every=3),
    )


def explore3d_repro_3d() -> TrainConfig:
    """Explore3D-v1 reduced so that 5 seeds of CountBased and GRIM-CountBased run in about 125 minutes on 2 cores.

    `repro-2d`'s reductions (the `quick` config: 200 SAC updates of batch 256, the reduced VAE
    schedule with the reward VAE trained every 3rd epoch from epoch 10, the betas of
    ``studies/vae_beta_probe.py``; exploration from epoch 5, a 10,000-state buffer) on
    Explore3D, with the paper's 3D clustering (EfficientNet-Lite0 features, PCA 25, k = 25, fit
    on at most 2,000 states), evaluation on the 20 test goals every 5 epochs, 10 at a time.
    """
    cfg = playground_repro_2d()
    return dataclasses.replace(
        cfg,
        env_id="grimgep/Explore3D-v1",
        test_sets=("objects",),
        epochs=REPRO_3D_EPOCHS,
        eval_parallel=10,
        grim=dataclasses.replace(
            cfg.grim, clustering=ClusteringConfig(embedder="pretrained", n_clusters=25, fit_max_states=2000)
        ),
    )


#: Epochs of `repro-3d`: 5 seeds of both methods in about two hours of a 2-core CPU (the pilot's
#: timings that sized it: ``docs/repro-3d``).
REPRO_3D_EPOCHS = 100


def _perf(base: TrainConfig, env_id: str, epochs: int) -> TrainConfig:
    """A `repro-*` base at the learnability probe's budget (``docs/probe``): 1000 SAC updates of
    batch 256 per epoch ([400, 300] networks), a 50,000-state buffer, evaluation every 10 epochs."""
    return dataclasses.replace(
        base, env_id=env_id, epochs=epochs, sac_updates_per_epoch=1000, buffer_capacity=50_000, eval_every=10
    )


def playground_perf_2d() -> TrainConfig:
    """`repro-2d` on PlaygroundRGB-v2 at the probe's budget for :data:`PERF_2D_EPOCHS` epochs.

    v2, not v1: with v1's colours every Object-room test goal is nearer to the Start room than to
    the Object room as reset leaves it, in pixels and in the reward VAE's latents, and the probe
    never left the Start room (``docs/probe``)."""
    return _perf(playground_repro_2d(), "grimgep/PlaygroundRGB-v2", PERF_2D_EPOCHS)


def explore3d_perf_3d() -> TrainConfig:
    """`repro-3d` at the probe's budget for :data:`PERF_3D_EPOCHS` epochs: there the probe's test
    F1 passed 1.5 x CountBased's at `repro-3d` (``docs/probe``)."""
    return _perf(explore3d_repro_3d(), "grimgep/Explore3D-v1", PERF_3D_EPOCHS)


#: Epochs of `perf-2d` and `perf-3d`. The probe (``docs/probe``) passed the 3D target by epoch 30
#: at this budget and kept rising to 100; in 2D no budget that fits learnt an Object-room goal, so
#: the 2D sweep gets fewer epochs (its Start-room success passed 0.9 by epoch 60 on v2). The
#: probe's epoch times that sized the sweeps: ``docs/probe``.
PERF_2D_EPOCHS = 60
PERF_3D_EPOCHS = 100


#: The paper's horizon: Table 1 is measured at epoch 1000, after a 10,000-step random warm-up.
HORIZON_EPOCHS = 1000
HORIZON_WARMUP = 10_000


def explore3d_horizon(sac_updates: int) -> TrainConfig:
    """`perf-3d` at the paper's horizon: :data:`HORIZON_EPOCHS` epochs after the paper's
    :data:`HORIZON_WARMUP`-step random warm-up, rlkit's 100,000-state replay buffer,
    ``sac_updates`` SAC updates of batch 256 per epoch, and float32 (bf16 is fast on AMX CPUs only,
    so a sweep resumed on another machine keeps its numbers and its pace)."""
    return dataclasses.replace(
        explore3d_perf_3d(),
        epochs=HORIZON_EPOCHS,
        warmup_steps=HORIZON_WARMUP,
        buffer_capacity=100_000,
        sac_updates_per_epoch=sac_updates,
        precision=Precision.fp32,
    )


#: SAC updates per epoch of `horizon-3d`, chosen by the horizon pilot (``docs/horizon``).
HORIZON_UPDATES = 200
#: Epochs of `horizon-3d`: the longest horizon whose GRIM runs finish within about 3 hours of a
#: 2-core machine, two runs at a time (``docs/horizon``); a GRIM run's checkpoint (over 1 GB) is too
#: large to archive, so a run must end before the machine it runs on is given back.
HORIZON_3D_EPOCHS = 750


def explore3d_horizon_3d() -> TrainConfig:
    """`horizon-3d`'s config: :func:`explore3d_horizon` at :data:`HORIZON_UPDATES` SAC updates per
    epoch for :data:`HORIZON_3D_EPOCHS` epochs."""
    return dataclasses.replace(explore3d_horizon(HORIZON_UPDATES), epochs=HORIZON_3D_EPOCHS)


def explore3d_horizon_probe() -> TrainConfig:
    """`horizon-3d`'s config with the learnability probe's oracle goals (``TrainConfig.probe``): the
    experiment's ceiling, what the same agent learns when goal choice is perfect."""
    return dataclasses.replace(explore3d_horizon_3d(), probe=True)


#: Epochs of the clustering issue's diagnostic and pilot (``docs/horizon``): each run of `horizon-3d`'s
#: design finishes within about 3 hours of a 2-core machine.
HORIZON_SHORT_EPOCHS = 300


def explore3d_horizon_short() -> TrainConfig:
    """`horizon-3d`'s design for :data:`HORIZON_SHORT_EPOCHS` epochs (its diagnostic and pilots)."""
    return dataclasses.replace(explore3d_horizon_3d(), epochs=HORIZON_SHORT_EPOCHS)


#: `horizon-3d`'s methods, in the order they run: the CountBased pair, the paper's GRIM-UNI ablation,
#: then the fair start for new clusters (beyond the paper, 2 goals an epoch at most).
HORIZON_METHODS = (
    Method("countbased", -1.0),
    Method("grim-countbased", -1.0),
    Method("grim-countbased", -1.0, ClusterSampling.uni),
    Method("grim-countbased", -1.0, fair_start=2),
)


def playground_smoke() -> TrainConfig:
    """Seconds per run: for tests of the sweep machinery (learns nothing). It evaluates every 10th
    epoch and the last (the tests' runs of 2-5 epochs: the last only), where ``tiny`` evaluates
    every epoch, most of a ``tiny`` epoch's time."""
    return dataclasses.replace(config_mod.tiny(), torch_threads=1, eval_every=10)


def _pairs(*methods: Method) -> tuple[Method, ...]:
    """Each method followed by its GRIM-wrapped version."""
    out = []
    for m in methods:
        out += [m, Method(GRIM_PREFIX + m.sampler, m.alpha, ClusterSampling.lp)]
    return tuple(out)


#: paper-2d's methods (and quick-2d's): each underlying IMGEP with and without GRIMGEP.
PAPER_2D_METHODS = _pairs(Method("skewfit", -1.0), Method("countbased", -1.0), Method("onlinerig"))

#: perf-2d's and perf-3d's methods: CountBased, wrapped by GRIMGEP with the paper's ALP and with the noise-aware one.
PERF_METHODS = (
    Method("countbased", -1.0),
    Method("grim-countbased", -1.0),
    Method("grim-countbased", -1.0, alp_estimator=AlpEstimator.denoised),
)

EXPERIMENTS: dict[str, Experiment] = {
    e.name: e
    for e in (
        Experiment(
            "paper-3d",
            "Table 1 and its figures: CountBased and Skew-Fit (α=-0.25, -0.75), with and without GRIMGEP, on Explore3D",
            explore3d_paper,
            _pairs(Method("countbased", -1.0), Method("skewfit", -0.25), Method("skewfit", -0.75)),
            seeds=15,
        ),
        Experiment(
            "ablation-3d",
            "GRIM-LP vs GRIM-UNI CountBased on Explore3D (cluster bandit by ALP vs uniform)",
            explore3d_paper,
            (Method("grim-countbased", -1.0, ClusterSampling.lp), Method("grim-countbased", -1.0, ClusterSampling.uni)),
            seeds=15,
        ),
        Experiment(
            "paper-2d",
            "Skew-Fit, CountBased and OnlineRIG, with and without GRIMGEP, on PlaygroundRGB",
            playground_paper,
            PAPER_2D_METHODS,
            seeds=10,
        ),
        Experiment(
            "ablation-2d",
            "GRIM-LP vs GRIM-UNI Skew-Fit and CountBased on PlaygroundRGB",
            playground_paper,
            (
                Method("grim-skewfit", -1.0, ClusterSampling.lp),
                Method("grim-skewfit", -1.0, ClusterSampling.uni),
                Method("grim-countbased", -1.0, ClusterSampling.lp),
                Method("grim-countbased", -1.0, ClusterSampling.uni),
            ),
            seeds=10,
        ),
        Experiment(
            "quick-2d",
            "paper-2d reduced for a 2-core CPU: the `quick` config, 40 epochs, 2 seeds",
            playground_quick_2d,
            PAPER_2D_METHODS,
            seeds=2,
        ),
        Experiment(
            "repro-2d",
            "the paper's 2D claim at a 2-core scale: Skew-Fit and CountBased with and without GRIMGEP on "
            "PlaygroundRGB-v1, 6 seeds",
            playground_repro_2d,
            _pairs(Method("skewfit", -1.0), Method("countbased", -1.0)),
            seeds=6,
        ),
        Experiment(
            "repro-3d",
            "Table 1's distractor effect at a 2-core scale: CountBased with and without GRIMGEP on Explore3D-v1, "
            "5 seeds",
            explore3d_repro_3d,
            _pairs(Method("countbased", -1.0)),
            seeds=5,
        ),
        Experiment(
            "perf-2d",
            "does GRIMGEP raise test performance where learning happens? CountBased, GRIM-CountBased and "
            "GRIM-CountBased with the noise-aware ALP on PlaygroundRGB-v2 at the probe's budget, 5 seeds",
            playground_perf_2d,
            PERF_METHODS,
            seeds=5,
        ),
        Experiment(
            "perf-3d",
            "does GRIMGEP raise test performance where learning happens? CountBased, GRIM-CountBased and "
            "GRIM-CountBased with the noise-aware ALP on Explore3D-v1 at the probe's budget, 5 seeds",
            explore3d_perf_3d,
            PERF_METHODS,
            seeds=5,
        ),
        *(
            Experiment(
                f"horizon-pilot-{u}",
                f"the horizon pilot: CountBased on Explore3D-v1 at the paper's warm-up and horizon, {u} SAC "
                "updates per epoch, fp32, one seed (GRIM-CountBased beside it for the phase benchmark)",
                functools.partial(explore3d_horizon, u),
                (Method("countbased", -1.0), Method("grim-countbased", -1.0)),
                seeds=1,
            )
            for u in (200, 1000)
        ),
        Experiment(
            "horizon-probe",
            "horizon-3d's ceiling: the learnability probe's oracle goals (OnlineRIG's agent) at horizon-3d's "
            "design, one seed",
            explore3d_horizon_probe,
            (Method("onlinerig", probe=True),),
            seeds=1,
        ),
        Experiment(
            "horizon-3d",
            "Table 1's CountBased comparison near the paper's horizon: CountBased, GRIM-CountBased, "
            "GRIM-UNI-CountBased and GRIM-CountBased with the fair start for new clusters on Explore3D-v1, "
            f"{HORIZON_3D_EPOCHS} epochs after the paper's warm-up, {HORIZON_UPDATES} SAC updates per epoch, fp32, "
            "4 seeds",
            explore3d_horizon_3d,
            HORIZON_METHODS,
            seeds=4,
        ),
        Experiment(
            "horizon-lean",
            "does a lean of the bandit reach the other rooms? GRIM-CountBased at horizon-3d's design with 30% of "
            f"its cluster draws sent to the cluster holding the most stored states outside the TV room (ground "
            f"truth: a diagnostic), {HORIZON_SHORT_EPOCHS} epochs, one seed",
            explore3d_horizon_short,
            (Method("grim-countbased", -1.0, oracle_lean=0.3),),
            seeds=1,
        ),
        Experiment(
            "horizon-clusters",
            "does a clustering that gives rare states their own clusters lead exploration out of the TV room? "
            "GRIM-CountBased at horizon-3d's design with its clustering fitted on a novelty-weighted sample, k = 50 "
            f"(beyond the paper), {HORIZON_SHORT_EPOCHS} epochs, 2 seeds",
            explore3d_horizon_short,
            (Method("grim-countbased", -1.0, novelty_fit_k=50),),
            seeds=2,
        ),
        Experiment(
            "smoke-2d",
            "the `tiny` config, Skew-Fit with and without GRIMGEP: checks the sweep machinery in seconds",
            playground_smoke,
            _pairs(Method("skewfit", -1.0)),
            seeds=2,
        ),
    )
}


#: The experiments grimgep ships (:func:`register_experiment` adds yours beside them).
BUILTIN_EXPERIMENTS: tuple[str, ...] = tuple(EXPERIMENTS)


def register_experiment(exp: Experiment) -> None:
    """Make ``exp`` a preset of ``grimgep sweep`` (from a module given to ``--imports``); its
    methods may name samplers registered the same way. The registries' rule
    (:data:`~grimgep.imgep.config.REGISTRY_RULE`): a built-in name is refused, one of yours
    registered again is replaced."""
    if exp.name in BUILTIN_EXPERIMENTS:
        raise ValueError(f"{exp.name!r} is a built-in experiment; register yours under another name")
    EXPERIMENTS[exp.name] = exp


def get(name: str) -> Experiment:
    if name not in EXPERIMENTS:
        raise ValueError(
            f"unknown experiment {name!r}; choose one of {sorted(EXPERIMENTS)}, or register yours with "
            "grimgep.suite.experiments.register_experiment in a module given to --imports"
        )
    return EXPERIMENTS[name]

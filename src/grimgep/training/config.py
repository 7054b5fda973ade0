"""Typed, validated training configuration and the named presets (`paper`, `quick`)."""

from __future__ import annotations

import dataclasses
import enum
import functools
import json
import pathlib
import types
import typing
from typing import Any

from grimgep import checks
from grimgep.grim.config import ClusteringConfig, ClusterSampling, GrimConfig
from grimgep.imgep.config import BUILTIN_SAMPLERS, HERConfig, SACConfig, SamplerConfig, VAEConfig, clustering_vae_config
from grimgep.perf import Precision
from grimgep.training import compat

#: Prefix of a `--sampler.name` that wraps the underlying sampler in GRIMGEP (`grim-countbased`).
GRIM_PREFIX = "grim-"


@dataclasses.dataclass(frozen=True)
class SamplerName:
    """A `--sampler.name` parsed once, where a run or a method is built: the underlying
    sampler's name (a key of ``grimgep.imgep.samplers.SAMPLERS``) and whether GRIMGEP wraps it."""

    underlying: str
    grim: bool

    @classmethod
    def parse(cls, name: str) -> SamplerName:
        """``grim-skewfit`` -> ``SamplerName("skewfit", grim=True)``; ``ValueError`` naming the choices."""
        grim = name.startswith(GRIM_PREFIX)
        underlying = name[len(GRIM_PREFIX) :] if grim else name
        if underlying in BUILTIN_SAMPLERS:  # known without importing the samplers (and torch)
            return cls(underlying, grim)
        from grimgep.imgep.samplers import sampler_entry  # the name table (user samplers register there)

        sampler_entry(underlying)  # ValueError naming the choices
        return cls(underlying, grim)

    def __str__(self) -> str:
        return GRIM_PREFIX * self.grim + self.underlying


@dataclasses.dataclass
class VAEScheduleConfig:
    """Gradient batches of the reward VAE per epoch (Skew-Fit's schedule by default). Epochs are
    numbered from 1; the phases count epochs before them (``early_until = 10``: epochs 1 to 10)."""

    warmup: int = 1000
    """Batches trained once after the warm-up rollouts, before RL starts."""
    early: int = 1000
    """Batches per epoch while epoch < early_until."""
    early_until: int = 10
    """End (exclusive) of the early phase."""
    mid: int = 200
    """Batches per epoch while early_until <= epoch < mid_until."""
    mid_until: int = 300
    """End (exclusive) of the middle phase."""
    mid_every: int = 1
    """Period of the middle phase (1: every epoch, Skew-Fit's; k: `mid` batches every k-th epoch)."""
    late: int = 200
    """Batches every late_every-th epoch afterwards."""
    late_every: int = 3
    """Period of the late phase."""

    def batches(self, epoch: int) -> int:
        """Batches of epoch ``epoch`` (1-based)."""
        epoch -= 1  # the phases below count epochs completed before this one
        if epoch < self.early_until:
            return self.early
        if epoch < self.mid_until:
            return self.mid if epoch % self.mid_every == 0 else 0
        return self.late if epoch % self.late_every == 0 else 0

    def validate(self) -> None:
        if min(self.warmup, self.early, self.mid, self.late) < 0 or self.late_every <= 0 or self.mid_every <= 0:
            raise ValueError("VAE schedule batch counts must be >= 0, and late_every and mid_every > 0")


@dataclasses.dataclass
class TrainConfig:
    """One training run of an IMGEP (optionally GRIMGEP-wrapped) agent."""

    env_id: str = "grimgep/PlaygroundRGB-v1"
    """Gymnasium id of the environment: grimgep's, or any env with uint8 image observations (resized to
    `image_size`; Discrete actions adapted: `grimgep.envs.adapters`). Another package's id needs its module
    imported (`--imports`, or `MODULE:ID`); `MiniWorld-*` ids import MiniWorld headless."""
    max_episode_steps: int = 0
    """Steps per episode (0: the env's registered limit, 50 for grimgep's envs)."""
    imports: tuple[str, ...] = ()
    """Python modules imported before the run is built, in every process (workers of sweeps too): they
    register envs (`gymnasium.register`) and goal samplers (`grimgep.imgep.samplers.register_sampler`)."""
    image_size: int = 48
    """Observation height and width."""
    test_sets: tuple[str, ...] | None = None
    """Test sets of the env to evaluate on, the first the headline `test_success`. None (the default): every
    test set the env offers, in its order (a new run stores them in its config.json); empty: no evaluation.
    An env offering no test goals (`grimgep.envs.protocol.Evaluator`) is not evaluated."""
    seed: int = 0
    """Seed of everything (numpy generator, torch generators, env resets)."""
    epochs: int = 1000
    """Training epochs."""
    warmup_steps: int = 10_000
    """Random-action env steps filling the buffer before training."""
    goals_per_epoch: int = 10
    """Goals (episodes, run as one vector of envs) per epoch."""
    sac_updates_per_epoch: int = 1000
    """SAC gradient steps per epoch."""
    start_exploration: int = 10
    """Epochs of uniform goal sampling before the sampler's priorities are used (10: from epoch 11)."""
    eval_every: int = 10
    """Evaluate on the test sets every this many epochs (and at the last epoch)."""
    eval_parallel: int = 25
    """Envs stepped together during evaluation (one test goal each)."""
    checkpoint_every: int = 10
    """Checkpoint every this many epochs (and at the last epoch)."""
    buffer_capacity: int = 100_000
    """States kept in the replay buffer."""
    device: str = "auto"
    """`auto` (CUDA when available), `cpu`, `cuda`, `cuda:1`..."""
    torch_threads: int = 0
    """torch intra-op threads on CPU (0: torch's default)."""
    precision: Precision = Precision.fp32
    """SAC's matrix products: `fp32`, `bf16` (mixed: hidden layers in bfloat16, masters, optimiser,
    losses and targets in float32) or `auto` (bf16 where the device has fast bf16 matrix units:
    AMX-BF16 CPUs, CUDA >= 8.0; fp32 elsewhere). A new run stores what `auto` resolved to."""
    sampler: SamplerConfig = dataclasses.field(default_factory=SamplerConfig)
    """Goal sampler of the underlying IMGEP."""
    vae: VAEConfig = dataclasses.field(default_factory=VAEConfig)
    """Reward VAE."""
    vae_schedule: VAEScheduleConfig = dataclasses.field(default_factory=VAEScheduleConfig)
    """Reward VAE training schedule."""
    sac: SACConfig = dataclasses.field(default_factory=SACConfig)
    """Goal-conditioned SAC."""
    her: HERConfig = dataclasses.field(default_factory=HERConfig)
    """HER relabelling fractions."""
    cluster_sampling: ClusterSampling = ClusterSampling.lp
    """GRIMGEP (`grim-*` samplers): clusters drawn by learning progress (`lp`) or uniformly (`uni`, GRIM-UNI)."""
    grim: GrimConfig = dataclasses.field(default_factory=GrimConfig)
    """GRIMGEP's hyperparameters (used by `grim-*` samplers)."""
    probe: bool = False
    """Diagnostic, never a method: the learnability probe. Exploration goals come from the env's ground
    truth, spread over the regions its test sets cover (`probe_states`), rendered even where the agent has
    never been; HER and VAE batches still come from `sampler`. It answers what this agent learns at this
    budget when goal choice is perfect (`grimgep.training.probe`)."""
    oracle_lean: float = 0.0
    """Diagnostic, never a method (GRIMGEP runs, envs whose rooms are known without rendering): after each
    refit, this share of GRIMGEP's cluster draws (every use) goes to the cluster holding the most stored
    states outside the start room by ground truth, the bandit keeping the rest. It answers whether the links
    after the bandit carry a lean towards the other rooms into stored states there (`grimgep chain`)."""
    tensorboard: bool = False
    """Also write TensorBoard event files into the run folder's `tb/` while training: every `metrics.csv`
    column as a scalar, the epoch's goal images and the test goals' final frames as images, and for
    GRIMGEP runs the bandit's cluster probabilities (`tensorboard --logdir RUN_OR_SWEEP`). Needs the
    `tensorboard` extra. Logging only: the run trains the same either way, and it may change on --resume."""
    tb_videos: int = 0
    """With `tensorboard`: at every evaluation, the first N episodes of each test set as one video per test set
    (tag `eval_video/<set>`: the N episodes side by side, each the goal beside the agent's view, step by step,
    with the latent distance and the score), played in TensorBoard's image panel. Logging only, like
    `tensorboard`; 0: none."""
    ground_truth: bool = True
    """Log the env's ground truth where it offers it (`grimgep.envs.protocol`): test evaluation, goal shares
    per category and label, cluster composition and quality. Off: training is the same, the logs poorer."""

    def validate(self, sampler_by_name: bool = True) -> SamplerName | None:
        """Every value; ``sampler_by_name=False`` when a Python sampler factory builds the sampler
        (``sampler.name`` is then only its label). Returns ``sampler.name`` parsed (None when
        ``sampler_by_name`` is False): a run validates once, in :func:`grimgep.training.resolve.resolve`,
        and keeps this."""
        for name in (
            "image_size",
            "epochs",
            "goals_per_epoch",
            "eval_every",
            "eval_parallel",
            "checkpoint_every",
            "buffer_capacity",
        ):
            if getattr(self, name) <= 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        for name in ("warmup_steps", "sac_updates_per_epoch", "start_exploration", "torch_threads", "tb_videos"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        if self.tb_videos and not self.tensorboard:
            raise ValueError(f"--tb-videos {self.tb_videos} writes videos into TensorBoard's events: add --tensorboard")
        if self.image_size < 8:
            raise ValueError(f"image_size must be >= 8 (the envs' smallest observation), got {self.image_size}")
        if self.max_episode_steps < 0:
            raise ValueError(f"max_episode_steps must be >= 0 (0: the env's limit), got {self.max_episode_steps}")
        if self.imports:
            from grimgep.envs import import_modules

            import_modules(self.imports)  # they may register the sampler named next
        name = SamplerName.parse(self.sampler.name) if sampler_by_name else None
        self.sampler.validate()
        self.precision = checks.choice(Precision, self.precision, "precision")  # typed from here on
        self.cluster_sampling = checks.choice(ClusterSampling, self.cluster_sampling, "cluster_sampling")
        if self.probe and name is not None and name.grim:
            raise ValueError(
                f"--probe replaces the exploration goals, so GRIMGEP ({self.sampler.name}) would learn nothing "
                "from them; give the probe an underlying sampler (e.g. --sampler.name onlinerig)"
            )
        if not 0.0 <= self.oracle_lean < 1.0:
            raise ValueError(f"oracle_lean must be in [0, 1), got {self.oracle_lean}")
        if self.oracle_lean and name is not None and not name.grim:
            raise ValueError(
                f"--oracle-lean leans GRIMGEP's cluster draws; {self.sampler.name} draws no clusters "
                "(give a grim-* sampler, e.g. --sampler.name grim-countbased)"
            )
        self.grim.validate()
        self.vae.validate()
        self.vae_schedule.validate()
        self.sac.validate()
        self.her.validate()
        return name


def resolve_test_sets(requested: tuple[str, ...] | None, offered: tuple[str, ...] | None) -> tuple[str, ...]:
    """The test sets a run evaluates on: ``requested``, or every set the env ``offered`` (in its order)
    when ``requested`` is None; ``()`` when the env offers none (``offered`` None: no evaluator)."""
    if requested is not None:
        return tuple(requested)
    return tuple(offered or ())


def paper() -> TrainConfig:
    """The paper's values (RIG / Skew-Fit Visual Door hyperparameters): a GPU config."""
    return TrainConfig()


#: Reduced configs' betas in rlkit's reading (mean over the 48 * 48 * 3 pixel values).
QUICK_REWARD_BETA = 2.0 / (48 * 48 * 3)
QUICK_CLUSTERING_BETA = 1.0 / (48 * 48 * 3)


def quick() -> TrainConfig:
    """Reduced config that learns Start-room goals on a 2-core CPU in minutes."""
    return TrainConfig(
        precision=Precision.auto,  # bf16 on AMX CPUs: the learning comparison in docs/precision
        epochs=150,
        warmup_steps=2000,
        sac_updates_per_epoch=200,
        eval_every=5,
        checkpoint_every=10,
        buffer_capacity=20_000,
        vae_schedule=VAEScheduleConfig(warmup=400, early=100, early_until=10, mid=25, mid_until=300, late=25),
        # rlkit's objective (squared error averaged over pixels) at beta 20 nearly collapses the
        # posterior on PlaygroundRGB (studies/vae_beta_probe.py: KL 0.05 nats per image after
        # 1400 batches, gripper-position probe R^2 0.22); beta 2 / 6912 (the same objective as a
        # per-image *sum* of squared errors at beta 2) keeps KL 5.2 and R^2 0.76.
        vae=VAEConfig(beta=QUICK_REWARD_BETA),
        sac=SACConfig(batch_size=256),
        # the clustering VAE likewise: beta 1 / 6912 (category probe accuracy 0.79 vs 0.64 at beta 1)
        grim=GrimConfig(
            clustering=ClusteringConfig(
                vae=dataclasses.replace(clustering_vae_config(), beta=QUICK_CLUSTERING_BETA),
                vae_batches_per_epoch=50,
                fit_max_states=2000,
                aic_candidates=(1, 3, 5, 7, 9, 11),
            )
        ),
    )


def demo() -> TrainConfig:
    """The main job (`make run`, bare `grimgep train`): `quick`'s agent for 20 epochs, minutes on a 2-core CPU."""
    # quick's Start-room success passes 0.8 by epoch 10 (docs/training.md); 20 epochs show it with margin
    return dataclasses.replace(quick(), epochs=20)


def tiny() -> TrainConfig:
    """Seconds-long config for tests and smoke runs (learns nothing)."""
    return TrainConfig(
        precision=Precision.auto,
        epochs=2,
        warmup_steps=100,
        goals_per_epoch=2,
        sac_updates_per_epoch=3,
        start_exploration=1,
        eval_every=1,
        checkpoint_every=1,
        buffer_capacity=2000,
        vae_schedule=VAEScheduleConfig(warmup=2, early=2, mid=1, late=1),
        vae=VAEConfig(batch_size=16),
        sac=SACConfig(batch_size=32, hidden_sizes=(32, 32)),
        sampler=SamplerConfig(start_skew_epoch=0, skew_num_samples=2),
        grim=GrimConfig(
            clustering=ClusteringConfig(
                vae_batches_per_epoch=2, fit_max_states=200, aic_candidates=(1, 3), gmm_max_iter=20
            )
        ),
    )


PRESETS = {"paper": paper, "quick": quick, "demo": demo, "tiny": tiny}
#: The preset of a bare `grimgep train` (and `make run`).
DEFAULT_PRESET = "demo"


def to_dict(cfg: Any) -> dict:
    return dataclasses.asdict(cfg)


#: Fields of the clustering config that only one embedder reads.
EMBEDDER_FIELDS = {
    "vae": ("vae", "vae_batches_per_epoch"),
    "pretrained": ("backbone", "backbone_runtime", "backbone_input", "pca_dim"),
}


def used_fields(d: dict) -> dict:
    """A config dict (:func:`to_dict`) without the fields its run never reads: the other embedder's
    settings. Two runs whose used fields agree train identically (what sweeps compare)."""
    out = json.loads(json.dumps(d, default=str))
    clustering = out.get("grim", {}).get("clustering", {})
    for embedder, fields in EMBEDDER_FIELDS.items():
        if clustering.get("embedder") != embedder:
            for f in fields:
                clustering.pop(f, None)
    return out


def flatten(d: dict, prefix: str = "") -> dict[str, Any]:
    """Nested config dict -> ``{"grim.clustering.n_clusters": 0, ...}``."""
    out: dict[str, Any] = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(flatten(v, f"{prefix}{k}."))
        else:
            out[prefix + k] = v
    return out


def differences(a: TrainConfig, b: TrainConfig) -> dict[str, tuple[Any, Any]]:
    """``{dotted field: (value in a, value in b)}`` of the fields a run reads (:func:`used_fields`)."""
    fa, fb = flatten(used_fields(to_dict(a))), flatten(used_fields(to_dict(b)))
    # a new run stores what precision `auto` and test sets None resolved to; they ask for exactly that
    for x, y in ((fa, fb), (fb, fa)):
        if x.get("precision") == Precision.auto:
            x["precision"] = y.get("precision")
        if "test_sets" in x and x["test_sets"] is None:
            x["test_sets"] = y.get("test_sets")
    return {k: (fa.get(k), fb.get(k)) for k in sorted(set(fa) | set(fb)) if fa.get(k) != fb.get(k)}


def with_overrides(cfg: TrainConfig, overrides: dict[str, Any]) -> TrainConfig:
    """``cfg`` with dotted fields (:func:`flatten`'s keys) set to new values."""
    d = json.loads(json.dumps(to_dict(cfg), default=str))
    for key, v in overrides.items():
        *path, last = key.split(".")
        node = d
        for part in path:
            node = node[part]
        node[last] = list(v) if isinstance(v, tuple) else v
    return from_dict(d)


class ConfigError(ValueError):
    """A config dict with an unknown field or a value of the wrong type."""


@functools.cache
def _hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def _convert(where: str, hint: Any, v: Any) -> Any:
    """``v`` (from JSON) as a value of type ``hint``; :class:`ConfigError` naming ``where`` if it is not one."""
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin in (types.UnionType, typing.Union):
        if v is None and type(None) in args:
            return None
        (hint,) = [a for a in args if a is not type(None)]
        return _convert(where, hint, v)
    if origin is dict:
        if not isinstance(v, dict):
            raise ConfigError(f"{where} must be an object, got {v!r}")
        return {_convert(f"{where} key", args[0], k): _convert(f"{where}[{k!r}]", args[1], x) for k, x in v.items()}
    if origin is tuple:
        if not isinstance(v, (list, tuple)):
            raise ConfigError(f"{where} must be a list, got {v!r}")
        return tuple(_convert(f"{where}[{i}]", args[0], x) for i, x in enumerate(v))
    if isinstance(hint, type) and issubclass(hint, enum.Enum):
        try:
            return hint(v)
        except ValueError:
            raise ConfigError(f"{where} must be one of {[m.value for m in hint]}, got {v!r}") from None
    if hint is bool:
        ok = isinstance(v, bool)
    elif hint is int:
        ok = isinstance(v, int) and not isinstance(v, bool)
    elif hint is float:
        ok = isinstance(v, (int, float)) and not isinstance(v, bool)
        v = float(v) if ok else v
    elif hint is str:
        ok = isinstance(v, str)
    else:
        raise TypeError(f"no JSON reading of type {hint} ({where})")
    if not ok:
        raise ConfigError(f"{where} must be {hint.__name__}, got {v!r}")
    return v


def from_dict(d: dict) -> TrainConfig:
    """Rebuild a :class:`TrainConfig` from its JSON dict (tuples restored, every type checked).

    Raises :class:`ConfigError` naming the field for an unknown field or a value of the wrong type.
    """

    def build(cls, data, where):
        if not isinstance(data, dict):
            raise ConfigError(f"{where or 'the config'} must be an object of fields, got {data!r}")
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - names)
        if unknown:
            raise ConfigError(f"unknown field{'s' * (len(unknown) > 1)} {', '.join(where + k for k in unknown)}")
        kwargs = {}
        legacy = compat.LEGACY_DEFAULTS.get(cls.__name__, {})  # fields older config.json files lack
        for f in dataclasses.fields(cls):
            if f.name not in data:
                if f.name in legacy:
                    kwargs[f.name] = legacy[f.name]
                continue
            hint = _hints(cls)[f.name]
            if dataclasses.is_dataclass(hint):
                kwargs[f.name] = build(hint, data[f.name], f"{where}{f.name}.")
            else:
                kwargs[f.name] = _convert(where + f.name, hint, data[f.name])
        return cls(**kwargs)

    return build(TrainConfig, d, "")


def save(cfg: TrainConfig, path: pathlib.Path) -> None:
    path.write_text(json.dumps(to_dict(cfg), indent=2, default=str) + "\n")


def load(path: pathlib.Path, sampler_by_name: bool = True, validate: bool = True) -> TrainConfig:
    """A run's ``config.json``; a :class:`grimgep.training.runs.RunFileError` names what is wrong with it.
    ``validate=False``: fields and types only, for a caller that resolves the run next
    (:func:`grimgep.training.resolve.resolve` validates it)."""
    return load_named(path, sampler_by_name, validate)[0]


def load_named(
    path: pathlib.Path, sampler_by_name: bool = True, validate: bool = True
) -> tuple[TrainConfig, SamplerName | None]:
    """:func:`load`, with the sampler name its validation parsed (None: not validated, or not by name)."""
    from grimgep.training.runs import RunFileError

    path = pathlib.Path(path)
    remedy = "fix the file (see `grimgep train --help` for the fields), or pass --overwrite to start the run again"
    if not path.exists():
        raise RunFileError(path, "is missing: the folder is not a grimgep run", "choose another --run-dir")
    try:
        data = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise RunFileError(path, f"is not valid JSON ({e})", remedy) from None
    try:
        cfg = from_dict(data)
        name = cfg.validate(sampler_by_name) if validate else None
    except ValueError as e:
        raise RunFileError(path, f"is not a valid config: {e}", remedy) from None
    return cfg, name

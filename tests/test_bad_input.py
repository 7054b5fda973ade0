"""Bad input, table-driven: every case gets a clear error naming the problem.

CLI cases run ``grimgep.cli.main`` in this process and assert a non-zero exit, a message that
names the problem, no traceback, and that nothing on disk changed. API cases assert the
exception type and a message that names the argument; env cases also that the env is unchanged.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import pathlib
import shutil
import subprocess
import sys

import numpy as np
import pytest
import torch

from grimgep import checks, cli
from grimgep.envs import env_class
from grimgep.envs.playground import PlaygroundRGBEnv, PlaygroundState
from grimgep.grim import alp, bandit
from grimgep.imgep import samplers
from grimgep.training import config as config_mod
from grimgep.training import runs
from grimgep.training.lifecycle import train

TINY = ["train", "tiny", "--torch-threads", "1"]


@pytest.fixture(scope="module")
def base_run(tmp_path_factory) -> pathlib.Path:
    """A finished 2-epoch OnlineRIG run (two checkpoints: latest and previous)."""
    d = tmp_path_factory.mktemp("base") / "run"
    cfg = dataclasses.replace(config_mod.tiny(), torch_threads=1)
    train(cfg, d, progress=False)
    assert (d / runs.PREV_CHECKPOINT).exists()
    return d


def snapshot(root: pathlib.Path) -> dict[str, str]:
    """Every file and folder under ``root``: content hash (files) or 'dir'."""
    out = {}
    for p in sorted(root.rglob("*")):
        out[str(p.relative_to(root))] = "dir" if p.is_dir() else hashlib.sha256(p.read_bytes()).hexdigest()
    return out


def run_cli(argv: list[str], capsys) -> tuple[int, str]:
    code, text = 0, ""
    try:
        cli.main(argv)
    except SystemExit as e:
        if isinstance(e.code, str):
            code, text = 1, e.code
        else:
            code = 1 if e.code is None else int(e.code)
    out = capsys.readouterr()
    return code, out.out + out.err + text


# -- damage done to a copy of the base run ---------------------------------------------------
def write(name: str, data: bytes | str):
    def damage(run: pathlib.Path) -> None:
        p = run / name
        p.write_bytes(data) if isinstance(data, bytes) else p.write_text(data)

    return damage


def truncate(name: str, keep: float = 0.5):
    def damage(run: pathlib.Path) -> None:
        p = run / name
        p.write_bytes(p.read_bytes()[: int(p.stat().st_size * keep)])

    return damage


def delete(name: str):
    return lambda run: (run / name).unlink()


def edit_config(**fields):
    def damage(run: pathlib.Path) -> None:
        d = json.loads((run / runs.CONFIG).read_text())
        d.update(fields)
        (run / runs.CONFIG).write_text(json.dumps(d))

    return damage


def edit_metrics(fn):
    def damage(run: pathlib.Path) -> None:
        lines = (run / runs.METRICS).read_text().splitlines(keepends=True)
        (run / runs.METRICS).write_text("".join(fn(lines)))

    return damage


def other_checkpoint(run: pathlib.Path) -> None:
    torch.save({"weights": torch.zeros(3)}, run / runs.CHECKPOINT)


def damage_both_checkpoints(run: pathlib.Path) -> None:
    (run / runs.CHECKPOINT).write_bytes(b"")
    (run / runs.PREV_CHECKPOINT).write_bytes(b"garbage")


# (id, damage to the copied run or None, argv given root, expected text)
# "{run}" / "{root}" in argv are replaced by the copied run folder / the case's folder.
CLI_CASES = [
    # -- options of a new run: refused before any folder is made
    ("unknown-env", None, [*TINY, "--env-id", "grimgep/Nope-v0", "--run-dir", "{root}/new"], "unknown env id"),
    (
        "env-not-pixels",
        None,
        [*TINY, "--env-id", "CartPole-v1", "--run-dir", "{root}/new"],
        "not uint8 images (H, W, 3)",
    ),
    (
        "env-no-limit",
        None,
        [*TINY, "--env-id", "MiniWorld-OneRoom-v0", "--run-dir", "{root}/new"],
        "no episode limit",
    ),
    ("imports-missing", None, [*TINY, "--imports", "no_such_module", "--run-dir", "{root}/new"], "cannot import it"),
    (
        "options-of-a-builtin",
        None,
        [*TINY, "--sampler.name", "countbased", "--sampler.options", "power", "3", "--run-dir", "{root}/new"],
        "has no settings of its own",
    ),
    (
        "unknown-test-set",
        None,
        [*TINY, "--test-sets", "kitchen", "--run-dir", "{root}/new"],
        "unknown test set 'kitchen'",
    ),
    ("3d-test-set-on-2d", None, [*TINY, "--test-sets", "objects", "--run-dir", "{root}/new"], "unknown test set"),
    (
        "missing-backbone",
        None,
        [
            *TINY,
            "--sampler.name",
            "grim-countbased",
            "--grim.clustering.embedder",
            "pretrained",
            "--grim.clustering.backbone",
            "{root}/nope.pt",
            "--run-dir",
            "{root}/new",
        ],
        "neither 'efficientnet-lite0' nor an existing file",
    ),
    (
        "backbone-not-a-model",
        lambda run: (run.parent / "junk.pt").write_bytes(b"junk"),
        [
            *TINY,
            "--sampler.name",
            "grim-countbased",
            "--grim.clustering.embedder",
            "pretrained",
            "--grim.clustering.backbone",
            "{root}/junk.pt",
            "--run-dir",
            "{root}/new",
        ],
        "is not a TorchScript model",
    ),
    ("epochs-zero", None, [*TINY, "--epochs", "0", "--run-dir", "{root}/new"], "epochs must be > 0"),
    ("unknown-sampler", None, [*TINY, "--sampler.name", "novelty", "--run-dir", "{root}/new"], "unknown goal sampler"),
    (
        "alpha-positive",
        None,
        [*TINY, "--sampler.name", "skewfit", "--sampler.alpha", "0.5", "--run-dir", "{root}/new"],
        "alpha must be in [-1, 0]",
    ),
    (
        "buffer-below-one-epoch",
        None,
        [*TINY, "--buffer-capacity", "60", "--run-dir", "{root}/new"],
        "fewer than one epoch's 2",
    ),
    ("image-too-small", None, [*TINY, "--image-size", "4", "--run-dir", "{root}/new"], "image_size must be >= 8"),
    ("her-fractions", None, [*TINY, "--her.rollout", "0.9", "--run-dir", "{root}/new"], "HER fractions"),
    (
        "cluster-sampling",
        None,
        [*TINY, "--cluster-sampling", "best", "--run-dir", "{root}/new"],
        "invalid choice 'best'",
    ),
    ("negative-warmup", None, [*TINY, "--warmup-steps", "-5", "--run-dir", "{root}/new"], "warmup_steps must be >= 0"),
    (
        "negative-episode-steps",
        None,
        [*TINY, "--max-episode-steps", "-1", "--run-dir", "{root}/new"],
        "max_episode_steps must be >= 0",
    ),
    (
        "resume-and-overwrite",
        None,
        [*TINY, "--resume", "--overwrite", "--run-dir", "{run}"],
        "either --resume or --overwrite",
    ),
    # -- run folders
    ("existing-folder", None, [*TINY, "--run-dir", "{run}"], "already exists; pass --resume"),
    ("resume-missing", None, [*TINY, "--resume", "--run-dir", "{root}/nowhere"], "does not exist"),
    (
        "resume-empty",
        lambda run: (run.parent / "empty").mkdir(),
        [*TINY, "--resume", "--run-dir", "{root}/empty"],
        "is empty",
    ),
    ("resume-no-run-dir", None, ["train", "tiny", "--resume"], "--resume needs the --run-dir"),
    (
        "resume-not-a-run",
        lambda run: ((run.parent / "mine").mkdir(), (run.parent / "mine" / "a.txt").write_text("x")),
        [*TINY, "--resume", "--run-dir", "{root}/mine"],
        "not a grimgep run",
    ),
    (
        "resume-other-sampler",
        None,
        [*TINY, "--resume", "--run-dir", "{run}", "--sampler.name", "countbased"],
        "sampler.name: run has 'onlinerig', given 'countbased'",
    ),
    (
        "resume-other-seed-and-lr",
        None,
        [*TINY, "--resume", "--run-dir", "{run}", "--seed", "3", "--sac.lr", "0.01"],
        "seed: run has 0, given 3",
    ),
    (
        "resume-option-at-preset-default",
        None,
        ["train", "quick", "--resume", "--run-dir", "{run}", "--buffer-capacity", "20000"],
        "buffer_capacity: run has 2000, given 20000",
    ),
    (
        "resume-fewer-epochs",
        None,
        [*TINY, "--resume", "--run-dir", "{run}", "--epochs", "1"],
        "already trained 2 epochs",
    ),
    ("resume-cuda", None, [*TINY, "--resume", "--run-dir", "{run}", "--device", "cuda"], "CUDA is not available"),
    ("new-run-cuda", None, [*TINY, "--device", "cuda", "--run-dir", "{root}/new"], "CUDA is not available"),
    ("run-in-use", "lock", [*TINY, "--resume", "--run-dir", "{run}"], f"is in use by process {os.getpid()}"),
    ("overwrite-in-use", "lock", [*TINY, "--overwrite", "--run-dir", "{run}"], "is in use by process"),
    # -- damaged files on --resume
    (
        "checkpoint-empty",
        write(runs.CHECKPOINT, b""),
        [*TINY, "--resume", "--run-dir", "{run}"],
        "checkpoint.pt: is empty",
    ),
    (
        "checkpoint-truncated",
        truncate(runs.CHECKPOINT),
        [*TINY, "--resume", "--run-dir", "{run}"],
        "cannot be read as a checkpoint",
    ),
    (
        "checkpoint-random",
        write(runs.CHECKPOINT, os.urandom(4096)),
        [*TINY, "--resume", "--run-dir", "{run}"],
        "cannot be read as a checkpoint",
    ),
    (
        "checkpoint-other-dict",
        other_checkpoint,
        [*TINY, "--resume", "--run-dir", "{run}"],
        "is not a grimgep checkpoint",
    ),
    (
        "checkpoint-damaged-prev-whole",
        truncate(runs.CHECKPOINT),
        [*TINY, "--resume", "--run-dir", "{run}"],
        "checkpoint.prev.pt, epoch 1) is whole",
    ),
    (
        "checkpoints-both-damaged",
        damage_both_checkpoints,
        [*TINY, "--resume", "--run-dir", "{run}"],
        "no earlier checkpoint is kept",
    ),
    (
        "checkpoint-deleted",
        delete(runs.CHECKPOINT),
        [*TINY, "--resume", "--run-dir", "{run}"],
        "is missing, but the run",
    ),
    (
        "config-not-json",
        write(runs.CONFIG, "{epochs: 3"),
        [*TINY, "--resume", "--run-dir", "{run}"],
        "is not valid JSON",
    ),
    ("config-empty", write(runs.CONFIG, ""), [*TINY, "--resume", "--run-dir", "{run}"], "is not valid JSON"),
    (
        "config-wrong-type",
        edit_config(epochs="many"),
        [*TINY, "--resume", "--run-dir", "{run}"],
        "epochs must be int, got 'many'",
    ),
    (
        "config-unknown-field",
        edit_config(learning_speed=3),
        [*TINY, "--resume", "--run-dir", "{run}"],
        "unknown field learning_speed",
    ),
    (
        "config-bad-value",
        edit_config(goals_per_epoch=-1),
        [*TINY, "--resume", "--run-dir", "{run}"],
        "goals_per_epoch must be > 0",
    ),
    ("config-a-list", write(runs.CONFIG, "[1, 2]"), [*TINY, "--resume", "--run-dir", "{run}"], "must be an object"),
    (
        "metrics-deleted",
        delete(runs.METRICS),
        [*TINY, "--resume", "--run-dir", "{run}"],
        "metrics.csv: is missing, but the checkpoint is at epoch 2",
    ),
    (
        "metrics-row-lost",
        edit_metrics(lambda lines: [lines[0], lines[2]]),
        [*TINY, "--resume", "--run-dir", "{run}"],
        "lacks the rows of epochs 1",
    ),
    (
        "metrics-row-twice",
        edit_metrics(lambda lines: [*lines, lines[-1]]),
        [*TINY, "--resume", "--run-dir", "{run}"],
        "holds epochs 2 more than once",
    ),
    (
        "metrics-garbage",
        write(runs.METRICS, "a,b\n1,2\n"),
        [*TINY, "--resume", "--run-dir", "{run}"],
        "not a metrics table",
    ),
    # -- the other subcommands
    ("eval-empty-checkpoint", write(runs.CHECKPOINT, b""), ["eval", "{run}"], "checkpoint.pt: is empty"),
    ("eval-unknown-test-set", None, ["eval", "{run}", "--test-sets", "kitchen"], "unknown test set 'kitchen'"),
    ("eval-missing-path", None, ["eval", "{root}/nowhere"], "nowhere does not exist"),
    ("eval-not-a-run", None, ["eval", "{root}"], "holds no config.json"),
    ("eval-cuda", None, ["eval", "{run}", "--device", "cuda"], "CUDA is not available"),
    ("eval-config-not-json", write(runs.CONFIG, "nope"), ["eval", "{run}"], "is not valid JSON"),
    (
        "rollout-zero-episodes",
        None,
        ["rollout", "--episodes", "0", "--out-dir", "{root}/strips"],
        "--episodes and --frames must be > 0",
    ),
    ("rollout-unknown-env", None, ["rollout", "--env-id", "Pong-v5", "--out-dir", "{root}/strips"], "unknown env id"),
    ("gallery-not-grim", None, ["gallery", "{run}"], "only grim-* runs have clusters"),
    ("gallery-per-cluster", None, ["gallery", "{run}", "--per-cluster", "0"], "--per-cluster must be > 0"),
    ("bandit-not-grim", None, ["bandit", "{run}"], "needs a grim-* run folder"),
    (
        "plot-no-runs",
        lambda run: (run.parent / "empty").mkdir(),
        ["plot", "{root}/empty"],
        "no run folder with metrics",
    ),
    (
        "plot-smooth-zero",
        None,
        ["plot", "{run}", "--smooth", "0", "--out", "{root}/figs"],
        "smoothing window must be >= 1",
    ),
    ("table-bad-epoch", None, ["table", "{run}", "--epoch", "99"], "no test performance at epoch 99"),
    ("table-unknown-test-set", None, ["table", "{run}", "--test-set", "kitchen"], "unknown test set 'kitchen'"),
    ("table-p-out-of-range", None, ["table", "{run}", "--p", "0"], "--p must be in (0, 1)"),
    ("plot-p-out-of-range", None, ["plot", "{run}", "--p", "2", "--out", "{root}/figs"], "--p must be in (0, 1)"),
    ("table-missing-path", None, ["table", "{root}/nowhere"], "does not exist"),
    ("sweep-zero-seeds", None, ["sweep", "smoke-2d", "--out", "{root}/sw", "--seeds", "0"], "--seeds must be > 0"),
    (
        "sweep-negative-retries",
        None,
        ["sweep", "smoke-2d", "--out", "{root}/sw", "--retries", "-1"],
        "--retries must be >= 0",
    ),
    ("sweep-into-a-run", None, ["sweep", "smoke-2d", "--out", "{run}", "--backend", "local"], "not a sweep folder"),
    ("sweep-out-a-file", None, ["sweep", "smoke-2d", "--out", "{run}/config.json"], "is a file, not a folder"),
    ("run-dir-a-file", None, [*TINY, "--run-dir", "{run}/metrics.csv"], "is a file, not a folder"),
    ("unknown-command", None, ["fly"], "unknown command 'fly'"),
]


def check_refused(name: str, code: int, text: str, expected: str) -> None:
    """What every refused command must show: a non-zero exit, the expected words, no traceback."""
    assert code != 0, f"{name}: accepted: {text[-2000:]}"
    assert expected in text, f"{name}: message does not name the problem: {text[-2000:]}"
    assert "Traceback" not in text, text


@pytest.mark.integration
@pytest.mark.parametrize("case", CLI_CASES, ids=[c[0] for c in CLI_CASES])
def test_cli_bad_input(case, base_run, tmp_path, capsys):
    name, damage, argv, expected = case
    run = tmp_path / "run"
    shutil.copytree(base_run, run)
    holder = None
    if damage == "lock":
        holder = runs.RunLock(run)  # another writer (this process, another open file description)
    elif damage is not None:
        damage(run)
    before = snapshot(tmp_path)
    argv = [a.replace("{run}", str(run)).replace("{root}", str(tmp_path)) for a in argv]
    try:
        code, text = run_cli(argv, capsys)
    finally:
        if holder is not None:
            holder.release()
    check_refused(name, code, text, expected)
    assert snapshot(tmp_path) == before, f"{name}: the refused command changed files"


@pytest.mark.integration
def test_corrected_command_works_after_a_refused_start(tmp_path, capsys):
    """A start refused for a bad option leaves nothing behind: the fixed command, same --run-dir, runs."""
    d = str(tmp_path / "run")
    code, text = run_cli([*TINY, "--epochs", "1", "--env-id", "grimgep/PlaygroundRGB-v7", "--run-dir", d], capsys)
    assert code != 0 and "unknown env id" in text and not (tmp_path / "run").exists()
    code, text = run_cli([*TINY, "--epochs", "1", "--run-dir", d], capsys)
    assert code == 0, text
    assert "run folder" in text and "warm-up: " in text and "reward VAE pre-training: 2 batches" in text


@pytest.mark.integration
def test_resume_extends_epochs_and_says_so(base_run, tmp_path, capsys):
    run = tmp_path / "run"
    shutil.copytree(base_run, run)
    code, text = run_cli([*TINY, "--resume", "--run-dir", str(run), "--epochs", "3"], capsys)
    assert code == 0, text
    assert "epochs 2 -> 3" in text and "resuming from epoch 2 of 3" in text
    assert [int(r["epoch"]) for r in runs.read_metrics(run / runs.METRICS)] == [1, 2, 3]
    assert config_mod.load(run / runs.CONFIG).epochs == 3


@pytest.mark.integration
def test_resume_from_the_previous_checkpoint_as_the_message_says(base_run, tmp_path, capsys):
    run = tmp_path / "run"
    shutil.copytree(base_run, run)
    truncate(runs.CHECKPOINT)(run)
    code, text = run_cli([*TINY, "--resume", "--run-dir", str(run)], capsys)
    assert code != 0 and "mv " in text
    os.replace(run / runs.PREV_CHECKPOINT, run / runs.CHECKPOINT)  # what the message says to do
    code, text = run_cli([*TINY, "--resume", "--run-dir", str(run)], capsys)
    assert code == 0, text
    assert "resuming from epoch 1 of 2" in text
    assert [int(r["epoch"]) for r in runs.read_metrics(run / runs.METRICS)] == [1, 2]


@pytest.mark.integration
def test_lock_is_released_when_its_holder_dies(tmp_path):
    """An flock dies with its process, however it ends: a child holds it and is SIGKILLed."""
    holder = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "import sys, time; from grimgep.training import runs; "
            "lock = runs.RunLock(sys.argv[1]); print('held', flush=True); time.sleep(120)",
            str(tmp_path),
        ],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert holder.stdout.readline().strip() == "held"
        with pytest.raises(runs.RunLockedError, match=f"in use by process {holder.pid}"):
            runs.RunLock(tmp_path)
    finally:
        holder.kill()
        holder.wait()
    runs.RunLock(tmp_path).release()  # free again


# -- the library API -------------------------------------------------------------------------
def playground_state_changes(env: PlaygroundRGBEnv, call) -> None:
    """``call(env)`` raises ValueError and leaves state and observation exactly as they were."""
    env.reset(seed=0)
    for _ in range(3):
        env.step(np.array([0.5, 0.2, 1.0]))
    state, obs = env.get_state(), env.render()
    with pytest.raises(ValueError) as err:
        call(env)
    after = env.get_state()
    for f in dataclasses.fields(PlaygroundState):
        np.testing.assert_array_equal(getattr(after, f.name), getattr(state, f.name))
    np.testing.assert_array_equal(env.render(), obs)
    return str(err.value)


def bad_state(**fields) -> PlaygroundState:
    s = PlaygroundState()
    for k, v in fields.items():
        setattr(s, k, v)
    return s


ENV_CASES = [
    ("nan-action", lambda e: e.step(np.array([np.nan, 0.0, 1.0])), "action must be finite"),
    ("inf-action", lambda e: e.step(np.array([0.0, np.inf, 0.0])), "action must be finite"),
    ("string-action", lambda e: e.step("left"), "action must be 3 numbers"),
    ("strings-action", lambda e: e.step(["a", "b", "c"]), "action must be 3 numbers"),
    ("short-action", lambda e: e.step(np.zeros(2)), "action must have shape (3,)"),
    ("none-action", lambda e: e.step(None), "action must"),
    ("set-state-none", lambda e: e.set_state(None), "state must be a PlaygroundState"),
    ("set-state-dict", lambda e: e.set_state({"pos": [0, 0, 0]}), "state must be a PlaygroundState"),
    ("set-state-nan", lambda e: e.set_state(bad_state(gripper=np.array([np.nan, 0.0]))), "state.gripper"),
    ("set-state-shape", lambda e: e.set_state(bad_state(objects=np.zeros(2))), "state.objects"),
    ("set-state-room", lambda e: e.set_state(bad_state(room=5)), "state.room"),
    ("render-state-none", lambda e: e.render_state(None), "state must be a PlaygroundState"),
]


@pytest.mark.parametrize("case", ENV_CASES, ids=[c[0] for c in ENV_CASES])
def test_playground_refuses_bad_input_and_stays_unchanged(case):
    _, call, expected = case
    assert expected in playground_state_changes(PlaygroundRGBEnv(), call)


def fake_images(n: int) -> np.ndarray:
    return np.zeros((n, 8, 8, 3), np.uint8)


SPACE10 = samplers.GoalSpace(10, np.ones(10, bool))


API_CASES = [
    ("normalise-negative", lambda: samplers.normalise([1.0, -1.0, 3.0]), "goal priorities must be >= 0"),
    ("normalise-nan", lambda: samplers.normalise([1.0, np.nan]), "goal priorities must be finite"),
    ("normalise-zero", lambda: samplers.normalise(np.zeros(4)), "all zero"),
    (
        "categorical-nan",
        lambda: samplers.categorical_sample(np.array([0.5, np.nan]), 3, np.random.default_rng(0)),
        "probs must be finite",
    ),
    (
        "categorical-negative",
        lambda: samplers.categorical_sample(np.array([1.5, -0.5]), 3, np.random.default_rng(0)),
        "probs must be >= 0",
    ),
    (
        "categorical-2d",
        lambda: samplers.categorical_sample(np.ones((2, 2)), 3, np.random.default_rng(0)),
        "probs must be 1-D",
    ),
    ("count-zero", lambda: samplers.count_priorities(np.array([0, 1, 2]), -1.0), "counts must be >= 1"),
    ("skew-nan", lambda: samplers.skew_weights(np.array([0.0, np.nan]), -1.0), "log_px must hold no NaN"),
    (
        "bandit-nan-alp",
        lambda: bandit.cluster_probabilities(np.array([0.1, np.nan]), np.ones(2, bool)),
        "alp must be finite",
    ),
    (
        "bandit-negative-alp",
        lambda: bandit.cluster_probabilities(np.array([0.1, -0.2]), np.ones(2, bool)),
        "alp must be >= 0",
    ),
    (
        "bandit-lengths",
        lambda: bandit.cluster_probabilities(np.array([0.1, 0.2, 0.3]), np.ones(2, bool)),
        "alp has 3 entries, expected 2",
    ),
    (
        "bandit-temperature",
        lambda: bandit.cluster_probabilities(np.ones(2), np.ones(2, bool), temperature=0.0),
        "temperature must be a finite number > 0",
    ),
    (
        "histories-lengths",
        lambda: alp.cluster_histories(np.ones(4), np.zeros(3, int), np.zeros(4, int), 2, 10),
        "clusters has 3 entries, expected 4",
    ),
    (
        "histories-cluster-range",
        lambda: alp.cluster_histories(np.ones(2), np.array([0, 5]), np.zeros(2, int), 2, 10),
        "clusters must lie in [0, 2)",
    ),
    (
        "histories-nan",
        lambda: alp.cluster_histories(np.array([1.0, np.nan]), np.zeros(2, int), np.zeros(2, int), 2, 10),
        "performance must be finite",
    ),
    (
        "histories-float-clusters",
        lambda: alp.cluster_histories(np.ones(2), np.array([0.5, 1.0]), np.zeros(2, int), 2, 5),
        "clusters must hold integers",
    ),
    ("alp-lengths", lambda: alp.alp_from_histories(np.zeros((2, 4)), np.array([1, 7])), "lengths must lie in [0, 5)"),
    ("mask-lengths", lambda: bandit.masked_distribution(np.ones(3), np.ones(4)), "p_imgep has 4 entries, expected 3"),
    ("mask-negative", lambda: bandit.masked_distribution(np.array([1.0, -1.0]), np.ones(2)), "prior must be >= 0"),
    (
        "cdf-labels",
        lambda: bandit.prepare_cluster_cdf(np.ones(3) / 3, np.array([0, 1, 4]), 3),
        "labels must lie in [0, 3)",
    ),
    ("cdf-lengths", lambda: bandit.prepare_cluster_cdf(np.ones(3) / 3, np.array([0, 1]), 3), "labels has 2 entries"),
    (
        "in-clusters-lengths",
        lambda: bandit.sample_in_clusters(np.ones(3), np.array([0, 1]), np.array([0]), np.random.default_rng(0)),
        "labels has 2 entries",
    ),
    (
        "rig-add-states",
        lambda: samplers.OnlineRIG(samplers.SamplerConfig(), SPACE10).add_states(np.arange(3), fake_images(2)),
        "flat_idx has 3 entries, expected 2",
    ),
    (
        "skewfit-add-states",
        lambda: samplers.SkewFit(samplers.SamplerConfig(name="skewfit"), SPACE10).add_states(
            np.arange(2), fake_images(3)
        ),
        "flat_idx has 2 entries, expected 3",
    ),
    (
        "countbased-index",
        lambda: samplers.CountBased(samplers.SamplerConfig(name="countbased"), SPACE10).add_states(
            np.array([3, 10]), fake_images(2)
        ),
        "flat_idx must lie in [0, 10)",
    ),
    (
        "countbased-images",
        lambda: samplers.CountBased(samplers.SamplerConfig(name="countbased"), SPACE10).add_states(
            np.arange(2), np.zeros((2, 8, 8, 3))
        ),
        "images must be uint8",
    ),
    (
        "rig-more-than-held",
        lambda: held_sampler(samplers.OnlineRIG, "onlinerig").priorities(7),
        "OnlineRIG was asked for 7 states but holds 4",
    ),
    (
        "skewfit-more-than-held",
        lambda: held_sampler(samplers.SkewFit, "skewfit").priorities(5),
        "SkewFit was asked for 5 states but holds 4",
    ),
    (
        "countbased-more-than-held",
        lambda: held_sampler(samplers.CountBased, "countbased").state_counts(10),
        "CountBased was asked for 10 states but holds 4",
    ),
    (
        "countbased-priorities-more-than-held",
        lambda: held_sampler(samplers.CountBased, "countbased").priorities(5),
        "CountBased was asked for 5 states but holds 4",
    ),
    (
        "priorities-fewer-than-asked",
        lambda: short_priorities().goal_probs(),
        "Short.priorities(4) returned shape (3,), expected (4,)",
    ),
    ("config-type", lambda: config_mod.from_dict({"seed": 1.5}), "seed must be int"),
    ("config-bool", lambda: config_mod.from_dict({"epochs": True}), "epochs must be int"),
    ("config-unknown", lambda: config_mod.from_dict({"sac": {"lr2": 1}}), "unknown field sac.lr2"),
    ("config-tuple", lambda: config_mod.from_dict({"test_sets": "object"}), "test_sets must be a list"),
    ("env-class", lambda: env_class("CartPole-v9"), "unknown env id 'CartPole-v9'"),
    ("check-weights-2d", lambda: checks.weights("w", np.ones((2, 2))), "w must be 1-D"),
    (
        "config-enum",
        lambda: config_mod.from_dict({"cluster_sampling": "best"}),
        "cluster_sampling must be one of ['lp', 'uni']",
    ),
]


def held_sampler(cls, name: str):
    """A sampler of a 10-state space holding 4 states."""
    s = cls(samplers.SamplerConfig(name=name), SPACE10)
    s.add_states(np.arange(4), fake_images(4))
    return s


def short_priorities():
    """A user's sampler whose priorities come back shorter than asked."""

    class Short(samplers.PrioritySampler):
        def priorities(self, n_states):
            return np.ones(n_states - 1)

    s = Short(samplers.SamplerConfig(), SPACE10)
    s.add_states(np.arange(4), fake_images(4))
    s.begin_epoch(SPACE10.start_exploration + 1)
    return s


def check_api_case(call, expected: str) -> None:
    """``call()`` must raise ``ValueError`` whose message holds ``expected``."""
    with pytest.raises(ValueError) as err:
        call()
    assert expected in str(err.value), f"message does not name the problem: {err.value}"


@pytest.mark.parametrize("case", API_CASES, ids=[c[0] for c in API_CASES])
def test_api_bad_input(case):
    _, call, expected = case
    check_api_case(call, expected)


def test_the_checkers_fail_on_good_input_and_on_vague_messages(capsys):
    """The table's two checkers are able to fail: a call that is accepted, a message that does not
    name the problem, and a command that succeeds are each reported."""
    with pytest.raises(pytest.fail.Exception, match="DID NOT RAISE"):
        check_api_case(lambda: samplers.normalise([1.0, 2.0]), "goal priorities")
    with pytest.raises(AssertionError, match="does not name the problem"):
        check_api_case(lambda: samplers.normalise([1.0, -1.0]), "something else")
    code, text = run_cli(["--help"], capsys)
    with pytest.raises(AssertionError, match="accepted"):
        check_refused("help", code, text, "usage")
    with pytest.raises(AssertionError, match="does not name the problem"):
        check_refused("vague", 2, "error: no", "unknown env id")
    assert len({c[0] for c in CLI_CASES + ENV_CASES + API_CASES}) == len(CLI_CASES + ENV_CASES + API_CASES)


def negated_flags() -> list[tuple[str, str]]:
    """``(--no-flag, dotted field)`` of every negatable option of ``grimgep train``, from tyro's parser."""
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        parser = cli.tyro.extras.get_parser(cli.TrainCommand, default=cli.TrainCommand(config=config_mod.tiny()))
    return sorted(
        (opt, a.dest.removeprefix("config.").replace("-", "_"))
        for a in parser._actions
        for opt in a.option_strings
        if opt.startswith("--no-") and a.dest.startswith("config.")
    )


def test_every_negatable_train_option_is_found():
    assert {f for _, f in negated_flags()} >= {"tensorboard", "ground_truth", "probe"}


@pytest.mark.integration
@pytest.mark.parametrize(("flag", "field"), negated_flags())
def test_a_negated_flag_on_resume_is_applied_or_refused_never_ignored(tmp_path, capsys, flag, field):
    """A run started with ``--X``, resumed with ``--no-X``: a resumable option (``tensorboard``) is
    applied, saved and said; any other is refused naming it. Never silently kept as it was."""
    from grimgep.training.lifecycle import RESUMABLE

    run = tmp_path / "run"
    code, text = run_cli([*TINY, "--epochs", "1", "--" + flag.removeprefix("--no-"), "--run-dir", str(run)], capsys)
    assert code == 0, text
    assert getattr(config_mod.load(run / runs.CONFIG), field) is True
    code, text = run_cli([*TINY, "--resume", "--run-dir", str(run), "--epochs", "2", flag], capsys)
    if field in RESUMABLE:
        assert code == 0, text
        assert f"{field} True -> False" in text
        assert getattr(config_mod.load(run / runs.CONFIG), field) is False
        if field == "tensorboard":  # the resumed epoch wrote no second event file
            assert len(list((run / "tb").glob("events.out.tfevents.*"))) == 1
    else:
        assert code != 0 and f"{field}: run has True, given False" in text, text
        assert getattr(config_mod.load(run / runs.CONFIG), field) is True

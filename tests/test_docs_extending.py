"""The code of the "Bring your own environment", "Write your own goal sampler" and "Bring your own
embedder" pages, run as written."""

from __future__ import annotations

import os
import pathlib
import subprocess
import sys

import numpy as np
import pytest

from grimgep.training import runs

DOCS = pathlib.Path(__file__).resolve().parents[1] / "docs" / "extending"


def block(page: str, marker: str) -> str:
    """The ```python block right after ``<!-- marker -->`` in ``docs/extending/page``."""
    text = (DOCS / page).read_text()
    after = text.split(f"<!-- {marker} -->", 1)[1]
    return after.split("```python", 1)[1].split("```", 1)[0]


@pytest.fixture
def newest_module(tmp_path, monkeypatch):
    """The sampler page's ``newest.py``, importable, registered; removed from every table after."""
    from grimgep.imgep import samplers
    from grimgep.suite import experiments

    (tmp_path / "newest.py").write_text(block("sampler.md", "newest.py"))
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.chdir(tmp_path)
    yield tmp_path
    sys.modules.pop("newest", None)
    samplers.SAMPLERS.pop("newest", None)
    experiments.EXPERIMENTS.pop("newest-demo", None)


@pytest.fixture
def colours_module(tmp_path, monkeypatch):
    """The embedder page's ``colours.py``, importable, registered; unregistered after."""
    from grimgep.grim import clustering
    from grimgep.grim.config import EMBEDDER_NAMES

    (tmp_path / "colours.py").write_text(block("embedder.md", "colours.py"))
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.chdir(tmp_path)
    yield tmp_path
    sys.modules.pop("colours", None)
    if clustering.EMBEDDERS.pop("grid-colours", None) is not None:
        EMBEDDER_NAMES.remove("grid-colours")


def test_own_embedder_is_an_embedder_and_embeds_grid_colours(colours_module):
    import colours

    from grimgep.grim import clustering

    emb = clustering.EMBEDDERS["grid-colours"](None, 10, (8, 8, 3), "cpu", 0)
    assert isinstance(emb, clustering.Embedder)
    img = np.zeros((1, 8, 8, 3), np.uint8)
    img[0, :2, :2] = 255  # the top-left cell of the 4 x 4 grid white, all else black
    x = emb.embed_new(np.array([0]), img)
    assert x.shape == (1, 48) and x[0, :3].tolist() == [1.0, 1.0, 1.0] and x[0, 3:].sum() == 0
    clustering.register_embedder("grid-colours", colours.GridColours)  # the module imported again: replaced
    assert clustering.EMBEDDER_NAMES.count("grid-colours") == 1


def test_an_embedder_lacking_methods_is_refused():
    from grimgep.grim.clustering import check_embedder, register_embedder

    class Half:
        def train(self, sample_images, candidates):
            return {}

    with pytest.raises(TypeError, match="lacks \\['add_states', 'embed_stored'"):
        check_embedder(Half())
    with pytest.raises(ValueError, match="non-empty string"):
        register_embedder("", Half)


def test_an_unregistered_embedder_names_the_import_option():
    from grimgep.grim.config import ClusteringConfig

    with pytest.raises(ValueError, match="unknown embedder 'grid-colours'.*register_embedder.*--imports"):
        ClusteringConfig(embedder="grid-colours").validate()


@pytest.mark.integration
def test_own_embedder_page_by_name_and_by_object(colours_module):
    """The page's command (a user's embedder by name, in a new process) and its by-object code."""
    out = cli(
        "train", "tiny", "--imports", "colours", "--sampler.name", "grim-countbased",
        "--grim.clustering.embedder", "grid-colours", "--run-dir", "runs/cli", cwd=colours_module,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr[-2000:]
    rows = runs.read_metrics(colours_module / "runs" / "cli" / runs.METRICS)
    assert rows[-1]["grim_active"] == "1"
    ns: dict = {}
    exec(compile(block("embedder.md", "embedder-by-object"), "embedder.md", "exec"), ns)  # noqa: S102
    rows = runs.read_metrics(colours_module / "runs" / "grim-colours" / runs.METRICS)
    assert ns["result"].epochs_done == 2 and rows[-1]["grim_active"] == "1"


@pytest.mark.integration
def test_own_env_page_runs(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    ns: dict = {}
    exec(compile(block("environment.md", "own-env"), "environment.md", "exec"), ns)  # noqa: S102
    assert ns["result"].epochs_done == 2 and ns["result"].last_test == {}
    rows = runs.read_metrics(tmp_path / "runs" / "lamp" / runs.METRICS)
    assert [int(r["epoch"]) for r in rows] == [1, 2] and not any(k.startswith("test_") for k in rows[0])
    exec(compile(block("environment.md", "own-env-evaluator"), "environment.md", "exec"), ns)  # noqa: S102
    assert set(ns["result"].last_test) == {"ends"}
    rows = runs.read_metrics(tmp_path / "runs" / "lamp-goals" / runs.METRICS)
    assert rows[-1]["test_ends"] != ""


@pytest.mark.integration
def test_own_sampler_page_by_object(newest_module):
    ns: dict = {}
    exec(compile(block("sampler.md", "by-object"), "sampler.md", "exec"), ns)  # noqa: S102
    rows = runs.read_metrics(newest_module / "runs" / "grim-newest-by-object" / runs.METRICS)
    assert ns["result"].epochs_done == 2 and [r["grim_active"] for r in rows] == ["0", "1"]


def test_own_sampler_settings_come_from_options(newest_module):
    import newest  # noqa: F401  (registers "newest")

    from grimgep.imgep import samplers
    from grimgep.imgep.config import SamplerConfig

    space = samplers.GoalSpace(20, samplers.np.ones(20, bool))
    s = samplers.make_sampler("newest", SamplerConfig(name="newest", options={"power": "3"}), space)
    assert s.cfg.power == 3.0
    with pytest.raises(ValueError, match="has no option pwr; its options are \\['power'\\]"):
        samplers.make_sampler("newest", SamplerConfig(name="newest", options={"pwr": "3"}), space)
    with pytest.raises(ValueError, match="option power must be float, got 'x'"):
        samplers.make_sampler("newest", SamplerConfig(name="newest", options={"power": "x"}), space)
    with pytest.raises(ValueError, match="power must be >= 0"):
        samplers.make_sampler("newest", SamplerConfig(name="newest", options={"power": "-1"}), space)
    with pytest.raises(ValueError, match="has no settings of its own"):
        samplers.make_sampler("countbased", SamplerConfig(options={"power": "3"}), space)


def cli(*args: str, cwd: pathlib.Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": f"{cwd}{os.pathsep}{os.environ.get('PYTHONPATH', '')}"}
    return subprocess.run(
        [sys.executable, "-m", "grimgep.cli", *args], cwd=cwd, env=env, capture_output=True, text=True, timeout=900
    )


@pytest.mark.integration
@pytest.mark.parametrize("backend", ["local", "ray"])
def test_own_sampler_page_from_the_cli_and_a_sweep(newest_module, backend):
    """The page's commands: a user's sampler by name with its own option, wrapped in GRIMGEP, in a
    new process; then a sweep of a user's experiment whose workers (spawned processes, Ray tasks)
    import the module (the training through the CLI once: it needs no backend)."""
    if backend == "local":
        out = cli(
            "train", "tiny", "--imports", "newest", "--sampler.name", "grim-newest", "--sampler.options", "power", "3",
            "--run-dir", "runs/cli", cwd=newest_module,
        )  # fmt: skip
        assert out.returncode == 0, out.stderr[-2000:]
        stored = (newest_module / "runs" / "cli" / runs.CONFIG).read_text()
        assert '"imports": [\n    "newest"\n  ]' in stored and '"power": "3"' in stored
    out = cli("sweep", "newest-demo", "--imports", "newest", "--backend", backend, "--jobs", "1", "--out", "sw",
              cwd=newest_module)  # fmt: skip
    assert out.returncode == 0, out.stderr[-2000:]
    assert (newest_module / "sw" / "grim-newest-a1" / "seed0" / runs.DONE).exists()
    assert (newest_module / "sw" / "newest-a1" / "seed0" / runs.DONE).exists()


def test_an_unregistered_sampler_names_the_import_option(tmp_path):
    out = cli("train", "tiny", "--sampler.name", "grim-newest", "--run-dir", "r", cwd=tmp_path)
    assert out.returncode != 0 and "unknown goal sampler 'newest'" in out.stderr and "--imports" in out.stderr
    assert not (tmp_path / "r").exists()


def test_an_installed_packages_sampler_is_found_by_its_entry_point(tmp_path):
    """A package that declares ``grimgep.samplers`` entry points needs no --imports: the name is
    looked up among installed distributions (a dist-info on the path here)."""
    (tmp_path / "newest_pkg.py").write_text(
        "import dataclasses\nfrom grimgep.imgep import samplers\n\n"
        "@dataclasses.dataclass\nclass Settings:\n    power: float = 2.0\n\n"
        "class Newest(samplers.OnlineRIG):\n    settings = Settings\n"
    )
    dist = tmp_path / "newest_pkg-1.0.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: newest-pkg\nVersion: 1.0\n")
    (dist / "entry_points.txt").write_text("[grimgep.samplers]\nnewest = newest_pkg:Newest\n")
    code = (
        "from grimgep.imgep import samplers; from grimgep.imgep.config import SamplerConfig; import numpy as np\n"
        "assert 'newest' not in samplers.SAMPLERS\n"
        "s = samplers.make_sampler('newest', SamplerConfig(), samplers.GoalSpace(10, np.ones(10, bool)))\n"
        "print(type(s).__name__, 'newest' in samplers.SAMPLERS, s.cfg.power)"
    )
    env = {**os.environ, "PYTHONPATH": f"{tmp_path}{os.pathsep}{os.environ.get('PYTHONPATH', '')}"}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, cwd=tmp_path)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.split() == ["Newest", "True", "2.0"]  # its settings class, from the factory's attribute

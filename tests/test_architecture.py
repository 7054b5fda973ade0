"""The package tree's import rule, the light config import, extras and the plug-in example."""

from __future__ import annotations

import ast
import pathlib
import re
import subprocess
import sys

import numpy as np
import pytest

SRC = pathlib.Path(__file__).resolve().parents[1] / "src" / "grimgep"

#: Layer of each subpackage, lowest first: a module may import its own layer and those below.
LAYERS = {"base": 0, "envs": 1, "imgep": 1, "grim": 2, "training": 3, "suite": 4, "cli": 5}
BASE = {"checks", "perf", "extras"}  # leaf modules every layer may use


def layer_of(module: str) -> str:
    """``grimgep.grim.bandit`` -> ``grim``; top-level leaf modules -> ``base``."""
    parts = module.split(".")
    if len(parts) == 1:  # the package's __init__ registers the envs: it sits with them
        return "envs"
    top = parts[1]
    if top in BASE:
        return "base"
    return top


def grimgep_imports(path: pathlib.Path) -> list[str]:
    """Every ``grimgep...`` module a file imports (at any depth of the file)."""
    out = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("grimgep"):
            out += [node.module] if node.module != "grimgep" else [f"grimgep.{a.name}" for a in node.names]
        elif isinstance(node, ast.Import):
            out += [a.name for a in node.names if a.name.startswith("grimgep")]
    return out


def modules() -> list[tuple[str, pathlib.Path]]:
    out = []
    for p in sorted(SRC.rglob("*.py")):
        rel = p.relative_to(SRC.parent).with_suffix("")
        out.append((".".join(rel.parts).removesuffix(".__init__"), p))
    return out


def test_imports_go_one_way():
    bad = []
    for name, path in modules():
        mine = layer_of(name)
        for imp in grimgep_imports(path):
            theirs = layer_of(imp)
            if imp == "grimgep":  # the package itself (registers the envs)
                continue
            if mine == "imgep" and theirs == "envs" or mine == "envs" and theirs == "imgep":
                bad.append(f"{name} -> {imp} (envs and imgep are independent)")
            elif LAYERS[theirs] > LAYERS[mine]:
                bad.append(f"{name} -> {imp}")
    assert not bad, "imports against the layering:\n" + "\n".join(bad)


def test_the_rule_catches_an_upward_import(tmp_path):
    """The checker itself: a grim module importing the suite is reported."""
    f = tmp_path / "x.py"
    f.write_text("from grimgep.suite import plots\nimport grimgep.training.loop\n")
    assert grimgep_imports(f) == ["grimgep.suite", "grimgep.training.loop"]
    assert LAYERS[layer_of("grimgep.suite")] > LAYERS[layer_of("grimgep.grim.wrapper")]


def test_config_and_cli_import_without_torch():
    code = (
        "import sys, grimgep.cli, grimgep.training.config as c; c.tiny().validate(); "
        "print(sorted(m for m in ('torch', 'sklearn', 'ray', 'matplotlib', 'miniworld') if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_missing_extra_names_it(monkeypatch):
    from grimgep import extras

    with pytest.raises(extras.MissingExtraError, match=re.escape("pip install 'grimgep[plots]'")):
        extras.require("matplotlib_not_installed_here", "plots")
    assert issubclass(extras.MissingExtraError, ImportError)


def test_readme_plug_in_example_runs(tmp_path):
    """The README's example: a user's sampler, wrapped in GRIMGEP in three lines, samples goals."""
    readme = (SRC.parents[1] / "README.md").read_text()
    block = readme.split("<!-- plug-in example -->")[1].split("```python")[1].split("```")[0]
    ns: dict = {}
    exec(compile(block, "README.md", "exec"), ns)  # noqa: S102
    sampler, rng = ns["sampler"], np.random.default_rng(0)
    from grimgep.grim.wrapper import Grimgep

    assert isinstance(sampler, Grimgep) and type(sampler.inner).__name__ == "Newest"
    space = sampler.space
    images = rng.integers(0, 255, (space.capacity, 48, 48, 3), dtype=np.uint8)
    sampler.add_states(np.arange(space.capacity), images)
    sampler.begin_epoch(0)
    goals = sampler.sample_goals(4, rng)
    assert goals.shape == (4,) and space.candidates[goals].all()


GROUND_TRUTH_API = (
    "categories",
    "label_names",
    "room_names",
    "test_set_names",
    "gt_dim",
    "state_vectors",
    "ground_truth",
    "test_states",
    "evaluate",
    "render_state",
    "get_state",
    "set_state",
)


@pytest.mark.parametrize(
    "env_id",
    [
        "grimgep/PlaygroundRGB-v1",
        "grimgep/PlaygroundRGB-v0",
        pytest.param("grimgep/Explore3D-v1", marks=pytest.mark.integration),
        pytest.param("grimgep/Explore3D-v0", marks=pytest.mark.integration),
    ],
)
def test_every_env_offers_the_ground_truth_api(env_id):
    """What the loop and the analysis ask of an env (``GroundTruthEnv``), on every registered id."""
    from grimgep.envs import ENV_IDS, env_class, one_per_process

    assert env_id in ENV_IDS
    cls = env_class(env_id)
    missing = [a for a in GROUND_TRUTH_API if not hasattr(cls, a)]
    assert not missing, f"{cls.__name__} lacks {missing}"
    assert set(cls.label_names) >= {"tv_on"} and cls.test_set_names and cls.room_names
    assert one_per_process(env_id) == ("Explore3D" in env_id)  # read from metadata, not from the id

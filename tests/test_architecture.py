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


def violations(tree: dict[str, list[str]]) -> list[str]:
    """``{module: the grimgep modules it imports}`` -> every import against the layering."""
    bad = []
    for name, imports in tree.items():
        mine = layer_of(name)
        for imp in imports:
            theirs = layer_of(imp)
            if imp == "grimgep":  # the package itself (registers the envs)
                continue
            if mine == "imgep" and theirs == "envs" or mine == "envs" and theirs == "imgep":
                bad.append(f"{name} -> {imp} (envs and imgep are independent)")
            elif LAYERS[theirs] > LAYERS[mine]:
                bad.append(f"{name} -> {imp}")
    return bad


def test_imports_go_one_way():
    bad = violations({name: grimgep_imports(path) for name, path in modules()})
    assert not bad, "imports against the layering:\n" + "\n".join(bad)


def module_imports(path: pathlib.Path, known: set[str]) -> set[str]:
    """The grimgep modules of ``known`` a file imports, at any depth (type-only imports under
    ``TYPE_CHECKING`` included): ``from grimgep.training import config`` names the module
    ``grimgep.training.config``; a package's name stands for its ``__init__``."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("grimgep"):
            subs = {f"{node.module}.{a.name}" for a in node.names} & known
            out |= subs or ({node.module} & known)
        elif isinstance(node, ast.Import):
            out |= {a.name for a in node.names} & known
    return out


#: Top-level modules of grimgep that are modules, not packages: they form no package of their own.
BASE_MODULES = {f"grimgep.{m}" for m in (*BASE, "cli")}


def import_circles(tree: dict[str, set[str]]) -> list[list[str]]:
    """Every import circle between the modules of one package (``grimgep.training.*``...): a list of
    modules each importing the next, the last the first; each circle once, from its smallest module."""
    package = lambda m: ".".join(m.split(".")[:2]) if m.count(".") >= 1 else None  # noqa: E731
    graph = {  # grimgep.training and its modules form one package; the top-level grimgep none
        m: {i for i in imps if i != m and package(i) == package(m) and package(m) not in BASE_MODULES}
        for m, imps in tree.items()
        if package(m) is not None
    }
    circles = []

    def walk(start: str, node: str, path: list[str]) -> None:
        for nxt in sorted(graph.get(node, ())):
            if nxt == start:
                circles.append(path)
            elif nxt > start and nxt not in path:
                walk(start, nxt, path + [nxt])

    for m in sorted(graph):
        walk(m, m, [m])
    return circles


def test_no_import_circle_inside_a_package():
    known = {name for name, _ in modules()}
    circles = import_circles({name: module_imports(path, known) for name, path in modules()})
    assert not circles, "import circles (type-only imports count):\n" + "\n".join(" -> ".join(c) for c in circles)


def test_the_circle_finder_finds_circles_and_only_them(tmp_path):
    """On a small tree: a -> b -> c -> a (one of them type-only) is found once; a -> d is not a
    circle; x -> y across two packages is not inside one."""
    files = {
        "grimgep.training.a": "from grimgep.training import b\nfrom grimgep.training.d import f\n",
        "grimgep.training.b": "if TYPE_CHECKING:\n    from grimgep.training.c import T\n",
        "grimgep.training.c": "def g():\n    import grimgep.training.a\n",
        "grimgep.training.d": "",
        "grimgep.suite.x": "from grimgep.training import a\n",
    }
    for name, text in files.items():
        (tmp_path / f"{name}.py").write_text(text)
    tree = {name: module_imports(tmp_path / f"{name}.py", set(files)) for name in files}
    assert tree["grimgep.training.a"] == {"grimgep.training.b", "grimgep.training.d"}
    assert import_circles(tree) == [["grimgep.training.a", "grimgep.training.b", "grimgep.training.c"]]


def test_the_rule_catches_an_upward_import(tmp_path):
    """The checker itself, on a small tree written here: the upward and the sideways imports are
    reported, the downward and same-layer ones are not (inverting a comparison fails this)."""
    files = {
        "grimgep.grim.x": (
            "from grimgep.suite import plots\nimport grimgep.imgep.samplers\nfrom grimgep.grim import alp\n"
        ),
        "grimgep.imgep.y": "def f():\n    from grimgep.envs import adapters\n",  # at any depth of the file
        "grimgep.training.z": "import grimgep.training.loop\nfrom grimgep import checks\n",
    }
    tree = {}
    for name, text in files.items():
        f = tmp_path / f"{name}.py"
        f.write_text(text)
        tree[name] = grimgep_imports(f)
    assert tree["grimgep.grim.x"] == ["grimgep.suite", "grimgep.imgep.samplers", "grimgep.grim"]
    assert violations(tree) == [
        "grimgep.grim.x -> grimgep.suite",
        "grimgep.imgep.y -> grimgep.envs (envs and imgep are independent)",
    ]


#: The longest a function in ``src/`` may be, in lines (decorators and docstring included).
MAX_FUNCTION_LINES = 60


def long_functions(source: str, limit: int = MAX_FUNCTION_LINES) -> list[tuple[str, int]]:
    """``(name, lines)`` of every function longer than ``limit`` lines whose first line does not
    carry a ``# long:`` comment saying why."""
    lines = source.splitlines()
    out = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            n = node.end_lineno - node.lineno + 1
            if n > limit and "# long:" not in lines[node.lineno - 1]:
                out.append((node.name, n))
    return out


def test_no_function_is_longer_than_60_lines():
    too_long = [f"{name}: {fn} ({n} lines)" for name, p in modules() for fn, n in long_functions(p.read_text())]
    assert too_long == []


def test_the_length_rule_catches_a_long_function():
    body = "".join(f"    x{i} = {i}\n" for i in range(60))
    assert long_functions(f"def f():\n{body}") == [("f", 61)]
    assert long_functions(f"def f():  # long: one table, read top to bottom\n{body}") == []
    assert long_functions(f"def f():\n{body[: -len('    x59 = 59') - 1]}") == []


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


def test_plug_in_example_runs(tmp_path):
    """The GRIMGEP page's plug-in example (docs/grimgep.md): a user's sampler, wrapped in GRIMGEP
    in three lines, through a full cycle: stored states, an epoch's goals and their outcome
    (GRIMGEP fits, computes ALPs, sets its bandit), then goals drawn by cluster from the user's
    distribution masked to it."""
    page = (SRC.parents[1] / "docs" / "grimgep.md").read_text()
    block = page.split("<!-- plug-in example -->")[1].split("```python")[1].split("```")[0]
    ns: dict = {}
    exec(compile(block, "docs/grimgep.md", "exec"), ns)  # noqa: S102
    sampler, rng = ns["sampler"], np.random.default_rng(0)
    from grimgep.grim.wrapper import Grimgep
    from grimgep.imgep.samplers import EpochOutcome

    assert isinstance(sampler, Grimgep) and type(sampler.inner).__name__ == "Newest"
    space, n = sampler.space, sampler.space.capacity
    images = np.zeros((n, 48, 48, 3), np.uint8)
    images[: n // 2, :, :24] = 250  # two kinds of state for the clustering to find
    sampler.add_states(np.arange(n // 2), images[: n // 2])
    sampler.add_states(np.arange(n // 2, n), images[n // 2 :])  # newer: twice the priority
    sampler.begin_epoch(1)
    goals = sampler.sample_goals(4, rng)
    encode = lambda x: x.reshape(len(x), -1)[:, :3].astype(np.float32) / 255  # noqa: E731
    sampler.end_epoch(EpochOutcome(1, goals, images[goals], images[goals], images, encode, rng))
    sampler.begin_epoch(2)
    assert sampler.active and len(sampler.probs) >= 1  # fitted, ALPs and bandit set, exploring
    goals = sampler.sample_goals(4000, rng)
    assert space.candidates[goals].all()
    # the draws follow GRIMGEP's distribution: the bandit's cluster times Newest's masked priorities
    p = sampler.goal_probs()
    assert p[~space.candidates[: len(p)]].sum() == 0 and p.sum() == pytest.approx(1)
    freq = np.bincount(goals, minlength=len(p)) / len(goals)
    halves = [slice(0, n // 2), slice(n // 2, n)]
    for h in halves:
        assert abs(freq[h].sum() - p[h].sum()) < 0.03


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

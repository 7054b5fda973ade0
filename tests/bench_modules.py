"""Import a script of ``benchmarks/``, ``studies/`` or ``dev/`` (folders, not packages) as a module, for tests."""

from __future__ import annotations

import importlib.util
import pathlib
import sys
from types import ModuleType

ROOT = pathlib.Path(__file__).parents[1]


def load(name: str, folder: str = "benchmarks") -> ModuleType:
    """``<folder>/<name>.py`` as a module (executed once per call)."""
    spec = importlib.util.spec_from_file_location(name, ROOT / folder / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod  # dataclasses look their module up there
    spec.loader.exec_module(mod)
    return mod

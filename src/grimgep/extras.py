"""Optional dependencies, grouped as the package's extras (``pip install 'grimgep[all]'``,
what ``make setup`` installs). A missing one is reported by name, with the extra to install."""

from __future__ import annotations

import importlib
import types

#: extra -> what needs it (the extras themselves are listed in pyproject.toml)
EXTRAS: dict[str, str] = {
    "explore3d": "the Explore3D env",
    "pretrained": "the pretrained embedder (EfficientNet-Lite0, ONNX Runtime)",
    "sweep": "`grimgep sweep --backend ray`",
    "plots": "figures (`grimgep plot`, `gallery`, `bandit`)",
    "tensorboard": "`grimgep train --tensorboard` (TensorBoard event files)",
    "video": "MP4 videos (`grimgep eval --video`)",
}


class MissingExtraError(ImportError):
    """An optional dependency is not installed; the message names the extra that provides it."""


def require(module: str, extra: str) -> types.ModuleType:
    """``import module``, or :class:`MissingExtraError` naming ``extra`` (a key of :data:`EXTRAS`)."""
    try:
        return importlib.import_module(module)
    except ImportError as e:
        what = EXTRAS[extra]
        raise MissingExtraError(
            f"{what} needs the Python module {module!r} ({e}); install the extra: "
            f"pip install 'grimgep[{extra}]' (or `make setup`, which installs every extra)"
        ) from e

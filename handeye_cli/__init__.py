"""handeye: camera-to-robot (hand-eye) calibration from ChArUco images and robot poses.

The Python API is :mod:`handeye_cli.api`; its public names are importable from here
too, loaded on first use (PEP 562), so that ``import handeye_cli.core.geometry`` or
``handeye --help`` do not load OpenCV.
"""

from __future__ import annotations

import importlib
from typing import Any

from handeye_cli._version import __version__

__all__ = ["__version__"]


def __getattr__(name: str) -> Any:
    if name.startswith("__"):
        raise AttributeError(name)
    api = importlib.import_module("handeye_cli.api")
    if name in api.__all__:
        return getattr(api, name)
    raise AttributeError(f"module 'handeye_cli' has no attribute {name!r}")


def __dir__() -> list[str]:
    api = importlib.import_module("handeye_cli.api")
    return sorted(set(globals()) | set(api.__all__))

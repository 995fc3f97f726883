"""Shared pieces of the click commands: error handling, progress, formatting."""

from __future__ import annotations

import functools
import sys
from collections.abc import Callable
from typing import Any, TypeVar

import click
import numpy as np

from handeye_cli.core.errors import HandEyeError
from handeye_cli.core.geometry import quaternion_wxyz_from_rotation, rotvec_from_rotation, rpy_from_rotation

F = TypeVar("F", bound=Callable[..., Any])


class HandEyeClickError(click.ClickException):
    """A handeye error shown as one line with its exit status."""

    def __init__(self, message: str, exit_code: int) -> None:
        super().__init__(message)
        self.exit_code = exit_code

    def show(self, file: Any = None) -> None:
        click.echo(f"error: {self.format_message()}", err=True)


def handle_errors(func: F) -> F:
    """Turn handeye errors into one-line click errors with the right exit status."""

    @functools.wraps(func)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return func(*args, **kwargs)
        except HandEyeError as err:
            raise HandEyeClickError(str(err), err.exit_code) from err

    return wrapper  # type: ignore[return-value]


def progress_reporter(label: str) -> Callable[[int, int], None] | None:
    if not sys.stderr.isatty():
        return None

    def report(done: int, total: int) -> None:
        width = 30
        filled = int(width * done / max(total, 1))
        sys.stderr.write(f"\r{label} [{'#' * filled}{'.' * (width - filled)}] {done}/{total}")
        if done == total:
            sys.stderr.write("\n")
        sys.stderr.flush()

    return report


def format_transform(name: str, a2b: np.ndarray, indent: str = "  ") -> list[str]:
    """Human lines for one transform: translation mm, rotation vector, quaternion, RPY."""
    rot = a2b[:3, :3]
    t_mm = a2b[:3, 3] * 1000.0
    rv = rotvec_from_rotation(rot)
    q = quaternion_wxyz_from_rotation(rot)
    rpy = np.rad2deg(rpy_from_rotation(rot))
    return [
        f"{name} (maps {name.split('2')[0]}-frame points into the {name.split('2')[1]} frame):",
        f"{indent}translation [mm]          {t_mm[0]:10.3f} {t_mm[1]:10.3f} {t_mm[2]:10.3f}",
        f"{indent}rotation vector [rad]     {rv[0]:10.6f} {rv[1]:10.6f} {rv[2]:10.6f}"
        f"   (angle {np.rad2deg(np.linalg.norm(rv)):.3f} deg)",
        f"{indent}quaternion (w, x, y, z)   {q[0]:10.6f} {q[1]:10.6f} {q[2]:10.6f} {q[3]:10.6f}",
        f"{indent}roll, pitch, yaw [deg]    {rpy[0]:10.4f} {rpy[1]:10.4f} {rpy[2]:10.4f}   (fixed axes x-y-z)",
    ]

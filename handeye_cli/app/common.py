"""Shared pieces of the click commands: error handling, option types, progress, formatting."""

from __future__ import annotations

import functools
import math
import re
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

import click
import numpy as np

from handeye_cli.app.advice import cli_words
from handeye_cli.core.errors import HandEyeError
from handeye_cli.core.geometry import quaternion_wxyz_from_rotation, rotvec_from_rotation, rpy_from_rotation

F = TypeVar("F", bound=Callable[..., Any])


_CONTROL = re.compile(r"[\x00-\x1f\x7f-\x9f\u2028\u2029]")


def one_line(text: str) -> str:
    """``text`` with line breaks and other control characters as escapes (``\\n``).

    A message may quote a file name or a value from a file, and those may hold a line
    break; the one-line promise of the command line holds anyway.
    """
    text = text.strip()
    return _CONTROL.sub(lambda m: m.group().encode("unicode_escape").decode("ascii"), text)


class HandEyeClickError(click.ClickException):
    """A handeye error shown as one line with its exit status."""

    def __init__(self, message: str, exit_code: int) -> None:
        super().__init__(message)
        self.exit_code = exit_code

    def show(self, file: Any = None) -> None:
        click.echo(f"error: {one_line(self.format_message())}", err=True)


def os_error_message(err: OSError) -> str:
    """One line for an OSError no handeye function turned into a domain error."""
    from handeye_cli.io.atomic import os_error_reason

    where = " -> ".join(str(f) for f in (err.filename, err.filename2) if f is not None)
    return f"{where}: {os_error_reason(err)}" if where else os_error_reason(err)


def handle_errors(func: F) -> F:
    """Turn handeye errors into one-line click errors with the right exit status.

    An :class:`OSError` that reaches here (a folder that cannot be created, a file that
    vanished mid-run) is one line too, exit status 1, naming the file and the reason.
    """

    @functools.wraps(func)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return func(*args, **kwargs)
        except HandEyeError as err:
            raise HandEyeClickError(cli_words(str(err)), err.exit_code) from err
        except OSError as err:
            raise HandEyeClickError(os_error_message(err), 1) from err

    return wrapper  # type: ignore[return-value]


class FiniteFloat(click.ParamType):
    """A finite number, optionally above (or at least) a minimum: the type of every float option.

    click's ``FloatRange`` accepts ``nan`` (every comparison with it is false) and ``inf``;
    this type refuses both, and says what it expected.

    Parameters
    ----------
    minimum : the smallest value allowed, or None.
    open_min : True when ``minimum`` itself is not allowed (``positive`` is ``FiniteFloat(0, True)``).
    maximum : the largest value allowed, or None.
    unit : the unit, for the message ("mm").
    """

    name = "number"

    def __init__(self, minimum: float | None = None, open_min: bool = False, maximum: float | None = None,
                 unit: str = "") -> None:
        self.minimum, self.open_min, self.maximum, self.unit = minimum, open_min, maximum, unit

    def _expected(self) -> str:
        unit = f" ({self.unit})" if self.unit else ""
        if self.minimum == 0 and self.open_min and self.maximum is None:
            return f"a positive number{unit}"
        parts = []
        if self.minimum is not None:
            parts.append(f"{'>' if self.open_min else '>='} {self.minimum:g}")
        if self.maximum is not None:
            parts.append(f"<= {self.maximum:g}")
        return f"a finite number{unit}" + (f" {' and '.join(parts)}" if parts else "")

    def convert(self, value: Any, param: click.Parameter | None, ctx: click.Context | None) -> float:
        if isinstance(value, float) and math.isfinite(value):
            number = value
        else:
            try:
                number = float(value)
            except (TypeError, ValueError):
                self.fail(f"{value!r} is not a number: expected {self._expected()}", param, ctx)
        if not math.isfinite(number):
            self.fail(f"{value!r} is not finite: expected {self._expected()}", param, ctx)
        low_bad = self.minimum is not None and (number <= self.minimum if self.open_min else number < self.minimum)
        high_bad = self.maximum is not None and number > self.maximum
        if low_bad or high_bad:
            self.fail(f"{number:g} is out of range: expected {self._expected()}", param, ctx)
        return number


#: On a non-terminal (a log, CI), a step says how far it is only once it has run this long ...
STATUS_AFTER_S = 10.0
#: ... and then at most this often.
STATUS_EVERY_S = 10.0


def robot_model_argument(ctx: click.Context, param: click.Parameter, value: str | None) -> str | None:
    """``--robot-model``: a preset name, or a file (``PRESET:FILE.conf`` a calibration file) that exists.

    Else a usage error (exit 2), as for any option naming a file that is not there; a file that
    exists but is not a robot model is bad data, for the command that reads it to say (exit 1).
    """
    if value is None:
        return None
    from handeye_cli.core.kinematics import PRESETS  # not at import: only with --robot-model

    preset, _, rest = value.partition(":")
    if value.strip().lower() in PRESETS or (rest and preset.strip().lower() in PRESETS and Path(rest).is_file()):
        return value
    if Path(value).is_file():  # a file whose name holds a colon too
        return value
    raise click.BadParameter(f"{value!r} is neither a robot preset ({', '.join(PRESETS)}) nor a robot model file "
                             "(URDF, kinematics YAML, or PRESET:calibration.conf) that exists")


def progress_reporter(label: str) -> Callable[[int, int], None]:
    """A ``progress(done, total)`` callback for a long step, on stderr.

    On a terminal: a bar redrawn in place. Elsewhere (a log file, CI): a counted status
    line (``detecting: 400/1000 images, 12 s``) once the step has run for
    :data:`STATUS_AFTER_S` seconds, then every :data:`STATUS_EVERY_S` seconds and at the
    end, so that short runs print nothing extra.
    """
    if sys.stderr.isatty():
        def bar(done: int, total: int) -> None:
            width = 30
            filled = int(width * done / max(total, 1))
            sys.stderr.write(f"\r{label} [{'#' * filled}{'.' * (width - filled)}] {done}/{total}")
            if done == total:
                sys.stderr.write("\n")
            sys.stderr.flush()

        return bar
    start = time.monotonic()
    last = [-1.0]

    def status(done: int, total: int) -> None:
        now = time.monotonic() - start
        due = now >= STATUS_AFTER_S and (now - last[0] >= STATUS_EVERY_S or done == total)
        if due and (done < total or last[0] >= 0):
            sys.stderr.write(f"{label}: {done}/{total} images, {now:.0f} s\n")
            sys.stderr.flush()
            last[0] = now

    return status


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

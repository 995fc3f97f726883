"""Errors raised by handeye.

Every error a user can cause derives from :class:`HandEyeError`. The command line
turns them into one line on stderr and an exit status: :class:`DataError` and its
subclasses (the files or the data are wrong) exit 1, :class:`UsageError` (the
command was called wrongly) exits 2. Messages say what is wrong and what to do.
"""

from __future__ import annotations

import re
from typing import Any


class Metavar(str):
    """A placeholder an :func:`option` shows unquoted: ``option("robot", Metavar("HOST"))``."""


def option(name: str, value: Any = True) -> str:
    """How a library message names a setting the caller can change.

    Library errors and notes speak of the data; where a setting fixes it, they name the
    setting with this function, in the Python API's keyword form between backticks:
    ``option("pose_units", "mm")`` is ```pose_units='mm'```, ``option("keep_all")`` is
    ```keep_all```. The command line shows each as its flag (``--pose-units mm``,
    ``--keep-all``; :func:`handeye_cli.app.advice.cli_words`), so neither kind of user
    reads advice about settings they cannot pass.

    Parameters
    ----------
    name : the keyword (``pose_units``); a name with an upper-case part is not allowed.
    value : True for a switch or a setting named on its own, else the value to give it
        (a :class:`Metavar` for a placeholder such as ``HOST``).
    """
    if not _OPTION_NAME.fullmatch(name):
        raise ValueError(f"not an option keyword: {name!r}")
    if value is True:
        return f"`{name}`"
    shown = str(value) if isinstance(value, Metavar) else repr(value)
    return f"`{name}={shown}`"


_OPTION_NAME = re.compile(r"[a-z][a-z0-9_]*")
#: an :func:`option` in a message: the keyword, then ``=value`` when one was given
OPTION_IN_TEXT = re.compile(r"`([a-z][a-z0-9_]*)(?:=([^`]*))?`")


class HandEyeError(Exception):
    """Base class of every error handeye raises on purpose."""

    exit_code = 1


class DataError(HandEyeError):
    """The input data are wrong or insufficient (exit status 1)."""


class UsageError(HandEyeError):
    """The command or function was called wrongly (exit status 2)."""

    exit_code = 2


class MissingExtraError(UsageError):
    """A feature needs an optional dependency that is not installed (exit status 2).

    The message names the ``handeye-cli`` extra that installs it, e.g. "handeye capture
    needs the ur extra (the ur_rtde robot client): pip install 'handeye-cli[ur]'".

    Parameters
    ----------
    extra : the extra of ``handeye-cli`` that installs the dependency (``"ur"``).
    purpose : what needs it, as the user called it (``"handeye capture"``).
    provides : what the dependency is (``"the ur_rtde robot client"``).
    reason : None when the dependency is absent; the import error when it is installed
        but cannot be imported (a broken install: the message says to reinstall it).
    """

    def __init__(self, extra: str, purpose: str, provides: str, reason: str | None = None) -> None:
        self.extra = extra
        self.purpose = purpose
        if reason is None:
            message = f"{purpose} needs the {extra} extra ({provides}): pip install 'handeye-cli[{extra}]'"
        else:
            message = (f"{purpose} needs the {extra} extra ({provides}), which is installed but cannot be "
                       f"imported ({reason}): reinstall it: pip install --force-reinstall 'handeye-cli[{extra}]'")
        super().__init__(message)


class PoseFileError(DataError):
    """A robot pose file could not be read; the message names file and line."""


class BoardFileError(DataError):
    """A board description file is malformed."""


class CameraFileError(DataError):
    """A camera intrinsics file is malformed."""


class ResultFileError(DataError):
    """A result file is not a handeye result or is malformed."""


class SessionError(DataError):
    """A session folder is incomplete or inconsistent."""


class DetectionError(DataError):
    """The calibration target could not be found in enough images."""


class SolveError(DataError):
    """The data do not determine the transform (too few or degenerate motions)."""


class RobotConnectionError(DataError):
    """The robot controller could not be reached or stopped streaming."""


class ImageFileError(DataError):
    """An image file is beyond the size limits or not an image format handeye reads."""


class OutputFileError(DataError, OSError):
    """An output file could not be written (a folder, a read-only or full disk...); the
    message names the file and the reason, and an existing file of that name is unchanged.

    It is an :class:`OSError` too, with the ``errno``, ``strerror`` and ``filename`` of
    the failure, so code that handles write failures as OSErrors keeps doing so.
    """

    def __init__(self, message: str, cause: OSError | None = None) -> None:
        super().__init__(message)
        if cause is not None:
            self.errno, self.strerror, self.filename = cause.errno, cause.strerror, cause.filename

    def __str__(self) -> str:
        return str(self.args[0]) if self.args else ""

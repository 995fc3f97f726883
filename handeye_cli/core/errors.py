"""Errors raised by handeye.

Every error a user can cause derives from :class:`HandEyeError`. The command line
turns them into one line on stderr and an exit status: :class:`DataError` and its
subclasses (the files or the data are wrong) exit 1, :class:`UsageError` (the
command was called wrongly) exits 2. Messages say what is wrong and what to do.
"""

from __future__ import annotations


class HandEyeError(Exception):
    """Base class of every error handeye raises on purpose."""

    exit_code = 1


class DataError(HandEyeError):
    """The input data are wrong or insufficient (exit status 1)."""


class UsageError(HandEyeError):
    """The command or function was called wrongly (exit status 2)."""

    exit_code = 2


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

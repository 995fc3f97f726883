"""Atomic file writes: write to a temporary name in the same folder, then rename."""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterable
from pathlib import Path


def atomic_write_bytes(path: str | os.PathLike[str], data: bytes) -> None:
    """Write ``data`` to ``path`` so that readers see the old file or the new one, never half.

    The data go to a temporary file in the same folder, are flushed to disk, and the
    temporary file is renamed over ``path``. On any error the temporary file is removed
    and ``path`` is untouched.
    """
    target = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
    try:
        # mkstemp makes the file private (0600); give it the mode a plain open() would.
        try:
            mode = target.stat().st_mode & 0o777
        except FileNotFoundError:
            mask = os.umask(0)
            os.umask(mask)
            mode = 0o666 & ~mask
        os.fchmod(fd, mode)
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, target)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise


def atomic_write_text(path: str | os.PathLike[str], text: str) -> None:
    """:func:`atomic_write_bytes` for UTF-8 text."""
    atomic_write_bytes(path, text.encode("utf-8"))


def _identity(path: Path) -> tuple[str, tuple[int, int] | None]:
    """(resolved path, (device, inode) when the file exists): two spellings of one file match."""
    try:
        st = path.stat()
        inode: tuple[int, int] | None = (st.st_dev, st.st_ino)
    except OSError:
        inode = None
    return os.path.realpath(path), inode


def refuse_overwriting_inputs(
    outputs: Iterable[tuple[str, str | os.PathLike[str] | None]],
    inputs: Iterable[str | os.PathLike[str] | None],
) -> None:
    """Refuse a run whose output would replace one of its inputs or another of its outputs.

    Parameters
    ----------
    outputs : (option name as the user typed it, path or None when not given) per output.
    inputs : every file the run reads (None entries are ignored).

    Paths are compared resolved (symlinks, ``..``) and by device and inode, so a hard
    link or another spelling of an input is caught too.

    Raises
    ------
    UsageError
        One line naming the option and the file (exit status 2); nothing has been written.
    """
    from handeye_cli.core.errors import UsageError

    seen_inputs: dict[str, Path] = {}
    seen_inodes: dict[tuple[int, int], Path] = {}
    for raw in inputs:
        if raw is None:
            continue
        path = Path(raw)
        real, inode = _identity(path)
        seen_inputs.setdefault(real, path)
        if inode is not None:
            seen_inodes.setdefault(inode, path)
    earlier: dict[str, str] = {}
    for option, raw in outputs:
        if raw is None:
            continue
        path = Path(raw)
        real, inode = _identity(path)
        source = seen_inputs.get(real) or (seen_inodes.get(inode) if inode is not None else None)
        if source is not None:
            raise UsageError(
                f"{option} {path} is an input of this run ({source}): writing it would destroy it; "
                "choose another output file"
            )
        if real in earlier:
            raise UsageError(
                f"{option} {path} is also the output of {earlier[real]}: give each output its own file"
            )
        earlier[real] = option

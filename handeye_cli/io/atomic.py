"""Atomic file writes: write to a temporary name in the same folder, then rename.

Every failure to write becomes one :class:`~handeye_cli.core.errors.OutputFileError`
naming the file and the reason (a folder, a read-only file system, a full disk,
permission denied); a file of that name that existed before is unchanged.
"""

from __future__ import annotations

import errno
import os
import stat
from collections.abc import Iterable
from pathlib import Path

from handeye_cli.core.errors import OutputFileError, UsageError

#: Plain words for the reasons a write fails most often (else the system's own text).
_REASONS = {errno.ENOSPC: "the disk is full (no space left on device)", errno.EDQUOT: "the disk quota is exceeded",
            errno.EROFS: "the file system is read-only", errno.EACCES: "permission denied",
            errno.EPERM: "operation not permitted", errno.EISDIR: "it is a folder",
            errno.ENAMETOOLONG: "the file name is too long"}


def os_error_reason(err: OSError) -> str:
    """A short lower-case reason for an :class:`OSError` ("the file system is read-only")."""
    if err.errno in _REASONS:
        return _REASONS[err.errno]
    text = err.strerror or str(err) or type(err).__name__
    return text[:1].lower() + text[1:]


def not_regular_file_kind(mode: int) -> str | None:
    """What a non-regular file is ("a folder", "a FIFO (named pipe)", ...), or None for a regular file."""
    if stat.S_ISREG(mode):
        return None
    if stat.S_ISDIR(mode):
        return "a folder"
    if stat.S_ISFIFO(mode):
        return "a FIFO (named pipe)"
    if stat.S_ISCHR(mode) or stat.S_ISBLK(mode):
        return "a device"
    if stat.S_ISSOCK(mode):
        return "a socket"
    return "not a regular file"


def input_file_problem(path: str | os.PathLike[str]) -> str | None:
    """Why ``path`` cannot be read as an input file, or None when it is a regular file.

    "does not exist", "is a folder", "is a FIFO (named pipe)", ...: reading a FIFO or a
    device would block or never end, so inputs must be regular files (links to them are fine).
    """
    try:
        st = os.stat(path)
    except FileNotFoundError:
        return "does not exist"
    except OSError as err:
        return f"cannot be read ({os_error_reason(err)})"
    kind = not_regular_file_kind(st.st_mode)
    if kind is None:
        return None
    return f"is {kind}, not a regular file" if kind.startswith("a ") else f"is {kind}"


def _write_into(target: Path, data: bytes) -> None:
    """Write into an existing device or pipe (``/dev/null``, ``/dev/stdout``, a shell's ``>(...)``)."""
    fd = os.open(target, os.O_WRONLY)
    try:
        view = memoryview(data)
        while view:
            done = os.write(fd, view)
            view = view[done:]
    finally:
        os.close(fd)


def _create_temporary(final: Path) -> tuple[int, str]:
    """A new file ``.NAME.<random>.tmp`` beside ``final``, opened for writing: (descriptor, path).

    Created exclusively (never an existing file or a link's target), with the mode a plain
    ``open()`` gives (0666 less the umask). Not :func:`tempfile.mkstemp`: loading
    :mod:`tempfile` (and the modules it imports) costs a folder solve ~5 ms.
    """
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_CLOEXEC", 0)
    for _ in range(100):
        tmp = str(final.parent / f".{final.name[:100]}.{os.urandom(6).hex()}.tmp")
        try:
            return os.open(tmp, flags, 0o666), tmp
        except FileExistsError:
            continue
    raise FileExistsError(errno.EEXIST, "no unused temporary file name", str(final.parent))


def atomic_write_bytes(path: str | os.PathLike[str], data: bytes) -> None:
    """Write ``data`` to ``path`` so that readers see the old file or the new one, never half.

    The data go to a temporary file in the same folder, are flushed to disk, and the
    temporary file is renamed over ``path``. On any error the temporary file is removed
    and ``path`` is untouched. A symbolic link is written through (the file it names is
    replaced, the link stays); a device or pipe (``/dev/null``, a shell's ``>(...)``) is
    written into, not replaced.

    Raises
    ------
    OutputFileError
        ``path`` is a folder, its folder does not exist, or the system refused the write
        (read-only file system, disk full, permission denied...): one line naming the
        file and the reason.
    """
    target = Path(path)
    try:
        st: os.stat_result | None = os.stat(target)
    except FileNotFoundError:
        st = None
    except OSError as err:
        raise OutputFileError(f"cannot write {target}: {os_error_reason(err)}", err) from err
    if st is not None and stat.S_ISDIR(st.st_mode):
        raise OutputFileError(f"cannot write {target}: it is a folder; give a file name",
                              IsADirectoryError(errno.EISDIR, os.strerror(errno.EISDIR), str(target)))
    kept = "the existing file is unchanged" if st is not None else "nothing was written"
    if st is not None and not stat.S_ISREG(st.st_mode):
        try:
            _write_into(target, data)
        except OSError as err:
            raise OutputFileError(f"cannot write {target}: {os_error_reason(err)}", err) from err
        return
    final = Path(os.path.realpath(target)) if target.is_symlink() else target
    if not final.parent.is_dir():
        raise OutputFileError(f"cannot write {target}: folder {final.parent} does not exist",
                              FileNotFoundError(errno.ENOENT, os.strerror(errno.ENOENT), str(final.parent)))
    try:
        fd, tmp = _create_temporary(final)
    except OSError as err:
        raise OutputFileError(f"cannot write {target} in {final.parent}: {os_error_reason(err)}; {kept}", err) from err
    try:
        if st is not None:
            os.fchmod(fd, st.st_mode & 0o777)  # the mode of the file it replaces
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, final)
    except BaseException as err:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        if isinstance(err, OSError):
            raise OutputFileError(f"cannot write {target}: {os_error_reason(err)}; {kept}", err) from err
        raise


def atomic_write_text(path: str | os.PathLike[str], text: str) -> None:
    """:func:`atomic_write_bytes` for UTF-8 text.

    Characters that are not valid Unicode (the lone surrogates Python makes of file names
    that are not UTF-8) are written as backslash escapes rather than failing the write.
    """
    atomic_write_bytes(path, text.encode("utf-8", "backslashreplace"))


def _identity(path: Path) -> tuple[str, tuple[int, int] | None]:
    """(resolved path, (device, inode) when the file exists): two spellings of one file match."""
    try:
        st = path.stat()
        inode: tuple[int, int] | None = (st.st_dev, st.st_ino)
    except OSError:
        inode = None
    return os.path.realpath(path), inode


def refuse_overwriting_inputs(outputs: Iterable[tuple[str, str | os.PathLike[str] | None]],
                              inputs: Iterable[str | os.PathLike[str] | None]) -> None:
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
            raise UsageError(f"{option} {path} is an input of this run ({source}): writing it would destroy it; "
                             "choose another output file")
        if real in earlier:
            raise UsageError(f"{option} {path} is also the output of {earlier[real]}: give each output its own file")
        earlier[real] = option

"""Atomic writes: every failure is one OutputFileError naming the file and the reason;
an existing file survives; devices and pipes are written into, never replaced."""

from __future__ import annotations

import errno
import os
import stat
from pathlib import Path

import pytest

from handeye_cli.core.errors import DataError, OutputFileError
from handeye_cli.io import atomic
from handeye_cli.io.atomic import atomic_write_bytes, atomic_write_text, input_file_problem


def test_a_folder_as_target_is_one_clear_error(tmp_path):
    with pytest.raises(OutputFileError, match=f"cannot write {tmp_path}: it is a folder; give a file name"):
        atomic_write_bytes(tmp_path, b"x")
    assert list(tmp_path.iterdir()) == []  # no temporary file left behind


def test_missing_folder(tmp_path):
    with pytest.raises(OutputFileError, match="folder .*no.* does not exist"):
        atomic_write_bytes(tmp_path / "no" / "x.yaml", b"x")


@pytest.mark.skipif(not Path("/dev/full").exists(), reason="needs /dev/full")
def test_disk_full_on_dev_full():
    # /dev/full is a device: written into (renaming over it would replace the device node)
    with pytest.raises(OutputFileError, match=r"cannot write /dev/full: the disk is full \(no space left on device\)"):
        atomic_write_bytes("/dev/full", b"x" * 100_000)
    assert stat.S_ISCHR(os.stat("/dev/full").st_mode)


def test_dev_null_and_a_pipe_are_written_into(tmp_path):
    atomic_write_bytes(os.devnull, b"ignored")
    assert stat.S_ISCHR(os.stat(os.devnull).st_mode)
    read_fd, write_fd = os.pipe()
    try:
        atomic_write_bytes(f"/proc/self/fd/{write_fd}", b"through the pipe")
        assert os.read(read_fd, 100) == b"through the pipe"
    finally:
        os.close(read_fd)
        os.close(write_fd)


@pytest.mark.skipif(os.geteuid() != 0 or not Path("/sys").is_dir(), reason="root: chmod does not stop writes")
def test_a_folder_root_cannot_write_in(tmp_path):
    # Tests run as root, where chmod 0o555 does not stop writes; sysfs refuses new files to root too.
    with pytest.raises(OutputFileError, match=r"cannot write /sys/handeye-test\.yaml in /sys: permission denied"):
        atomic_write_bytes("/sys/handeye-test.yaml", b"x")


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders")
def test_a_read_only_folder(tmp_path):
    tmp_path.chmod(0o555)
    try:
        with pytest.raises(OutputFileError, match="permission denied"):
            atomic_write_bytes(tmp_path / "x.yaml", b"x")
    finally:
        tmp_path.chmod(0o755)


@pytest.mark.parametrize(
    "code, reason",
    [(errno.EROFS, "the file system is read-only"), (errno.ENOSPC, "the disk is full (no space left on device)"),
     (errno.EDQUOT, "the disk quota is exceeded"), (errno.EIO, "input/output error")],
)
def test_write_failures_keep_the_old_file_and_say_why(tmp_path, monkeypatch, code, reason):
    target = tmp_path / "handeye.yaml"
    target.write_text("the earlier result\n")

    def failing_fsync(fd: int) -> None:
        raise OSError(code, os.strerror(code))

    monkeypatch.setattr(atomic.os, "fsync", failing_fsync)
    with pytest.raises(OutputFileError) as err:
        atomic_write_text(target, "new")
    assert str(err.value) == f"cannot write {target}: {reason}; the existing file is unchanged"
    assert target.read_text() == "the earlier result\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["handeye.yaml"]
    # it is an OSError too: code that handles write failures as OSErrors (capture) still does
    assert isinstance(err.value, OSError) and isinstance(err.value, DataError) and err.value.errno == code


def test_a_symlink_is_written_through(tmp_path):
    real = tmp_path / "results" / "v2.yaml"
    real.parent.mkdir()
    real.write_text("old")
    real.chmod(0o640)
    link = tmp_path / "handeye.yaml"
    link.symlink_to(real)
    atomic_write_text(link, "new")
    assert link.is_symlink() and real.read_text() == "new"
    assert stat.S_IMODE(real.stat().st_mode) == 0o640


def test_a_long_file_name_is_not_made_too_long_by_the_temporary_name(tmp_path):
    target = tmp_path / ("x" * 250 + ".yaml")
    atomic_write_text(target, "ok")
    assert target.read_text() == "ok"


def test_a_new_file_gets_the_mode_of_a_plain_open_and_an_existing_file_keeps_its_own(tmp_path):
    mask = os.umask(0o027)
    try:
        atomic_write_text(tmp_path / "new.yaml", "a")
        with open(tmp_path / "plain.yaml", "w") as fh:
            fh.write("a")
    finally:
        os.umask(mask)
    assert stat.S_IMODE((tmp_path / "new.yaml").stat().st_mode) == 0o640
    assert stat.S_IMODE((tmp_path / "plain.yaml").stat().st_mode) == 0o640
    (tmp_path / "new.yaml").chmod(0o604)
    atomic_write_text(tmp_path / "new.yaml", "b")
    assert stat.S_IMODE((tmp_path / "new.yaml").stat().st_mode) == 0o604
    assert (tmp_path / "new.yaml").read_text() == "b"


def test_a_file_that_has_the_temporary_name_already_is_left_alone(tmp_path, monkeypatch):
    draws = iter([b"\x00" * 6, b"\x00" * 6, b"\x01" * 6])
    monkeypatch.setattr(os, "urandom", lambda n: next(draws))
    taken = tmp_path / f".out.yaml.{'00' * 6}.tmp"
    taken.write_text("someone else's")
    atomic_write_text(tmp_path / "out.yaml", "ours")
    assert (tmp_path / "out.yaml").read_text() == "ours"
    assert taken.read_text() == "someone else's"
    assert sorted(p.name for p in tmp_path.iterdir()) == [taken.name, "out.yaml"]


def test_text_with_lone_surrogates_is_written(tmp_path):
    atomic_write_text(tmp_path / "x.txt", "image " + os.fsdecode(b"\xff.png"))
    assert (tmp_path / "x.txt").read_bytes() == b"image \\udcff.png"


def test_input_file_problem(tmp_path):
    os.mkfifo(tmp_path / "fifo")
    (tmp_path / "file").write_text("x")
    assert input_file_problem(tmp_path / "file") is None
    assert input_file_problem(tmp_path / "none") == "does not exist"
    assert input_file_problem(tmp_path) == "is a folder, not a regular file"
    assert input_file_problem(tmp_path / "fifo") == "is a FIFO (named pipe), not a regular file"
    assert input_file_problem("/dev/null") == "is a device, not a regular file"

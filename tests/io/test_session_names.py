"""Session folders: odd file names and things that are not files."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from handeye_cli.core.errors import SessionError, UsageError
from handeye_cli.io import session as session_module
from handeye_cli.io.session import list_images, resolve_image_name, resolve_session, scan_images
from handeye_cli.io.yamlio import display_name


def _session(root: Path) -> Path:
    (root / "images").mkdir(parents=True)
    (root / "robot.csv").write_text("image,x,y,z,rx,ry,rz\n")
    (root / "board.yaml").write_text("type: chessboard\n")
    return root


def test_names_that_are_not_utf8_are_left_out_with_a_reason(tmp_path):
    images = tmp_path / "images"
    images.mkdir()
    (images / "000.png").write_bytes(b"x")
    odd = os.fsdecode(b"Bild_\xe4.png")  # Latin-1 from an old copy
    (images / odd).write_bytes(b"x")
    (images / "sub.png").mkdir()
    os.mkfifo(images / "pipe.png")
    files, left_out = scan_images(images)
    assert [p.name for p in files] == ["000.png"] == [p.name for p in list_images(images)]
    assert left_out == {
        "Bild_\\xe4.png": "the file name is not valid UTF-8: left out (rename the file)",
        "sub.png": "a folder, not a regular file: left out",
        "pipe.png": "a FIFO (named pipe), not a regular file: left out",
    }
    assert display_name(odd) == "Bild_\\xe4.png" and display_name("Bild_ä.png") == "Bild_ä.png"


def test_too_many_images(tmp_path, monkeypatch):
    monkeypatch.setattr(session_module, "MAX_SESSION_IMAGES", 3)
    for k in range(5):
        (tmp_path / f"{k}.png").write_bytes(b"x")
    with pytest.raises(SessionError, match="holds more than 3 images, the most handeye reads"):
        list_images(tmp_path)


def test_image_names_must_stay_inside_the_images_folder(tmp_path):
    images = tmp_path / "images"
    images.mkdir()
    (images / "a.png").write_bytes(b"x")
    (tmp_path / "secret.png").write_bytes(b"x")
    (images / "link.png").symlink_to(tmp_path / "secret.png")
    assert resolve_image_name(images, "a.png", "f:2") == (images / "a.png").resolve()
    for bad in ["../secret.png", str(tmp_path / "secret.png"), "link.png", "..\\secret.png"]:
        with pytest.raises(SessionError, match="images folder|relative to"):
            resolve_image_name(images, bad, "f:2")
    with pytest.raises(SessionError, match="not found"):
        resolve_image_name(images, "b.png", "f:3")


def test_a_fifo_named_in_the_pose_file_is_not_called_missing(tmp_path):
    os.mkfifo(tmp_path / "frame.png")
    with pytest.raises(SessionError, match=r"robot.csv:2: image 'frame.png' in .* is a FIFO \(named pipe\)"):
        resolve_image_name(tmp_path, "frame.png", "robot.csv:2")
    with pytest.raises(SessionError, match="not found"):
        resolve_image_name(tmp_path, "none.png", "robot.csv:3")


@pytest.mark.parametrize("name", ["camera.yaml", "session.yaml", "board.yaml"])
@pytest.mark.parametrize("kind", ["folder", "fifo"])
def test_a_session_file_that_is_a_folder_or_fifo_is_refused(tmp_path, name, kind):
    root = _session(tmp_path / "s")
    target = root / name
    if target.exists():
        target.unlink()
    if kind == "folder":
        target.mkdir()
    else:
        os.mkfifo(target)
    what = "a folder" if kind == "folder" else r"a FIFO \(named pipe\)"
    with pytest.raises(SessionError, match=f"{name} is {what}, not a regular file: remove or rename it"):
        resolve_session(root)


def test_explicit_files_that_are_not_files(tmp_path):
    root = _session(tmp_path / "s")
    os.mkfifo(tmp_path / "cam.yaml")
    with pytest.raises(UsageError, match=r"camera file .*cam.yaml is a FIFO \(named pipe\), not a regular file"):
        resolve_session(root, camera=tmp_path / "cam.yaml")
    with pytest.raises(UsageError, match="board file .* is a folder, not a regular file"):
        resolve_session(root, board=tmp_path)
    with pytest.raises(UsageError, match="robot pose file .* does not exist"):
        resolve_session(root / "images", robot_poses=tmp_path / "none.csv")
    (root / "robot.csv").unlink()
    (root / "robot.csv").mkdir()
    with pytest.raises(SessionError, match="robot.csv is a folder, not a regular file: the robot poses must be a file"):
        resolve_session(root)

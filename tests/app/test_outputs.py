"""No command may write over one of its own inputs, or write two outputs to one path.

Each case runs the command as a user would, expects exit status 2 with one line, and
checks that every file of the session is byte-identical afterwards.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

import pytest
from click.testing import CliRunner

from handeye_cli.app.cli import main

from ..conftest import one_line_error

#: solves a session copy before refusing each output: part of the slow suite (pytest --full)
pytestmark = pytest.mark.slow


def _digests(folder: Path) -> dict[str, str]:
    return {
        str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


@pytest.fixture
def solved(session_copy) -> Path:
    """The session copy with a handeye.yaml written by solve."""
    result = CliRunner().invoke(main, ["solve", str(session_copy), "--jobs", "2"])
    assert result.exit_code == 0, result.output
    return session_copy


def _refused(args: list[str], session: Path, expect: str = "input of this run") -> str:
    before = _digests(session)
    result = CliRunner().invoke(main, args)
    assert result.exit_code == 2, result.output
    line = one_line_error(result)
    assert expect in line, line
    assert _digests(session) == before, "an input changed"
    return line


@pytest.mark.parametrize("victim", ["robot.csv", "board.yaml", "camera.yaml", "session.yaml", "images/000.png"])
def test_solve_refuses_output_on_an_input(session_copy, victim):
    s = session_copy
    images = sorted((s / "images").iterdir())
    target = images[0] if victim.startswith("images/") else s / victim
    line = _refused(
        ["solve", str(s / "images"), str(s / "robot.csv"), "--board", str(s / "board.yaml"),
         "--camera", str(s / "camera.yaml"), "-o", str(target)],
        s,
    )
    assert str(target) in line


def test_solve_refuses_another_spelling_and_a_hard_link(session_copy, tmp_path):
    s = session_copy
    spelled = s / "images" / ".." / "robot.csv"
    _refused(["solve", str(s), "-o", str(spelled)], s)
    link = tmp_path / "link.csv"
    os.link(s / "robot.csv", link)
    _refused(["solve", str(s), "-o", str(link)], s)
    sym = tmp_path / "sym.yaml"
    sym.symlink_to(s / "board.yaml")
    _refused(["solve", str(s), "-o", str(sym)], s)


def test_export_refuses_its_own_result_file(solved):
    _refused(["export", str(solved / "handeye.yaml"), "--format", "json", "-o", str(solved / "handeye.yaml")], solved)


def test_verify_refuses_two_outputs_on_one_path_and_inputs(solved, tmp_path):
    out = tmp_path / "r.out"
    _refused(["verify", str(solved / "handeye.yaml"), str(solved), "-o", str(out), "--report", str(out)],
             solved, expect="also the output of -o")
    assert not out.exists()
    _refused(["verify", str(solved / "handeye.yaml"), str(solved), "-o", str(solved / "handeye.yaml")], solved)
    _refused(["verify", str(solved / "handeye.yaml"), str(solved), "--report", str(solved / "robot.csv")], solved)


def test_board_check_refuses_to_annotate_over_the_image(session_copy):
    image = sorted((session_copy / "images").iterdir())[0]
    _refused(["board", "check", str(image), "--board", str(session_copy / "board.yaml"), "-o", str(image)],
             session_copy)


def test_board_create_keeps_existing_files_and_one_path_per_output(session_copy, tmp_path):
    s = session_copy
    image = sorted((s / "images").iterdir())[0]
    args = ["board", "create", "--squares", "8x6", "--square-mm", "30"]
    _refused(args + ["-o", str(s / "board.yaml"), "--image", str(image)], s, expect="exists")
    _refused(args + ["-o", str(tmp_path / "b.yaml"), "--image", str(tmp_path / "b.yaml")], s, expect="also the output")
    # an explicit --force replaces an existing board file (atomically), as asked
    existing = tmp_path / "old.yaml"
    existing.write_text("old\n")
    result = CliRunner().invoke(main, args + ["-o", str(existing), "--force"])
    assert result.exit_code == 0, result.output
    assert "charuco" in existing.read_text()


def test_intrinsics_refuses_to_write_over_the_board_file(session_copy):
    s = session_copy
    _refused(["intrinsics", str(s), "-o", str(s / "board.yaml"), "--force"], s)

"""``handeye capture-plan`` (:mod:`handeye_cli.app.capture_plan`), and the old spelling ``capture --plan``.

The moves themselves are tested against the controller emulator in tests/capture/test_planned.py.
"""

from __future__ import annotations

import pytest
from click.testing import CliRunner

from handeye_cli.app.capture_plan import OLD_SPELLING_NOTE, args_of_old_spelling
from handeye_cli.app.cli import main
from tests.conftest import one_line_error

#: The options only a planned capture has.
PLAN_ONLY = ("--execute", "--yes", "--skip-refused", "--joint-speed-deg-s", "--joint-acceleration-deg-s2",
             "--max-joint-move-deg")


def run(*args: object):
    return CliRunner().invoke(main, [str(a) for a in args])


def test_capture_plan_has_the_options_of_a_planned_capture():
    res = run("capture-plan", "--help")
    assert res.exit_code == 0, res.output + res.stderr
    assert "capture-plan [OPTIONS] PLAN.yaml" in res.output
    for option in (*PLAN_ONLY, "--robot HOST", "--camera SOURCE", "--out SESSION_DIR", "--board", "--resume",
                   "--settle", "--view [HOST:]PORT", "--view-allow-remote"):
        assert f"  {option}" in res.output, option
    for option in ("--plan", "--auto", "--setup", "--count", "--min-motion"):  # the plan says these
        assert f"  {option} " not in res.output, option
    assert "By default a dry run" in res.output


def test_capture_help_no_longer_lists_the_options_of_a_planned_capture():
    res = run("capture", "--help")
    assert res.exit_code == 0, res.output + res.stderr
    for option in ("--plan", *PLAN_ONLY):
        assert f"  {option} " not in res.output, option
    for option in ("--robot", "--camera", "--out", "--auto", "--count", "--min-motion", "--view"):
        assert f"  {option} " in res.output, option
    assert "handeye capture-plan PLAN.yaml" in res.output
    res = run("--help")
    assert res.exit_code == 0 and "  capture-plan " in res.output


@pytest.mark.parametrize("old, new", [
    (["capture", "--plan", "p.yaml", "--robot", "h"], ["capture-plan", "--robot", "h", "--", "p.yaml"]),
    (["capture", "--robot", "h", "--plan=p.yaml", "--execute"], ["capture-plan", "--robot", "h", "--execute", "--",
                                                                 "p.yaml"]),
    # a plan whose name starts with a dash is still the plan
    (["capture", "--plan", "-p.yaml", "--robot", "h"], ["capture-plan", "--robot", "h", "--", "-p.yaml"]),
    # the options capture --plan ignored stay ignored; --auto and --setup are passed on, for capture-plan to refuse
    (["capture", "--count", "3", "--plan", "p.yaml", "--min-motion=1,2", "--auto"],
     ["capture-plan", "--auto", "--", "p.yaml"]),
    (["-h", "capture", "--plan", "p.yaml"], ["-h", "capture-plan", "--", "p.yaml"]),
    (["capture", "--plan"], ["capture-plan", "--"]),  # no plan: capture-plan says what is missing
])
def test_the_old_spelling_becomes_capture_plan(old, new):
    assert args_of_old_spelling(old) == new


@pytest.mark.parametrize("args", [
    ["capture", "--robot", "h", "--camera", "0", "--out", "s"],
    ["capture-plan", "p.yaml", "--robot", "h"],
    ["plan", "--robot", "h"],  # --plan is capture's option only
    ["solve", "--plan", "x"],
    ["capture", "--robot", "h", "--", "--plan"],  # after --, not an option
    ["--version"],
    [],
])
def test_other_command_lines_are_left_alone(args):
    assert args_of_old_spelling(args) is None


def test_the_old_spelling_says_so_first_then_runs_capture_plan(tmp_path):
    (tmp_path / "plan.yaml").write_text("format: handeye-plan\n")
    for args in ((tmp_path / "plan.yaml", "--robot", "127.0.0.1"),  # not a plan file: exit 1
                 (tmp_path / "plan.yaml", "--robot", "127.0.0.1", "--camera", "0", "--out", tmp_path / "s",
                  "--execute"),  # no terminal to ask in: exit 2
                 (tmp_path / "none.yaml", "--robot", "127.0.0.1", "--joint-speed-deg-s", "nan")):
        new = run("capture-plan", *args)
        old = run("capture", "--plan", *args)
        assert new.exit_code in (1, 2) and old.exit_code == new.exit_code, (old.stderr, new.stderr)
        assert old.stdout == new.stdout
        assert old.stderr.splitlines() == [OLD_SPELLING_NOTE, one_line_error(new)]
    assert not (tmp_path / "s").exists()
    res = run("capture", "--plan", tmp_path / "plan.yaml", "--robot", "127.0.0.1", "--setup", "eye-in-hand")
    assert res.exit_code == 2 and res.stderr.splitlines()[0] == OLD_SPELLING_NOTE
    assert "No such option '--setup'" in res.stderr.splitlines()[1]


@pytest.mark.slow
def test_a_dry_run_through_both_spellings_prints_the_same(tmp_path):
    pytest.importorskip("rtde_control")
    from tests.capture.test_planned import TIME_SCALE, Twin, make_plan
    from tests.support.emulator_process import free_loopback_host, running_emulator

    (tmp_path / "twin").mkdir()
    twin = Twin(tmp_path / "twin")
    host = free_loopback_host()
    with running_emulator(twin.control(), host, time_scale=TIME_SCALE) as emulator:
        make_plan(twin, host, tmp_path / "plan.yaml", stations=3)
        new = run("capture-plan", tmp_path / "plan.yaml", "--robot", host)
        old = run("capture", "--plan", tmp_path / "plan.yaml", "--robot", host)
        moves = [e for e in emulator.commands() if e["command"].startswith("move")]
    assert new.exit_code == 0 and old.exit_code == 0, new.output + new.stderr + old.output + old.stderr
    assert "3 stations: 3 can be reached, 0 refused" in new.output and "dry run: nothing moved" in new.output
    assert old.stdout == new.stdout
    assert new.stderr == "" and old.stderr == OLD_SPELLING_NOTE + "\n"
    assert moves == []  # a dry run: nothing moved, through either spelling


@pytest.mark.parametrize("option", ["--execute", "--yes", "--skip-refused"])
def test_an_option_of_a_planned_capture_given_to_capture_names_capture_plan(tmp_path, option):
    res = CliRunner().invoke(main, ["capture", "--robot", "127.0.0.1", "--camera", "0", "--out", str(tmp_path / "s"),
                                    option])
    assert res.exit_code == 2
    line = one_line_error(res)
    assert line.startswith(f"error: {option} is an option of a planned capture: handeye capture-plan PLAN.yaml")
    assert not (tmp_path / "s").exists()

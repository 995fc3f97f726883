"""The touch test's option group: one TouchSettings, one-line errors for options that do not go together."""

from __future__ import annotations

import io
from pathlib import Path

import click
from click.testing import CliRunner

from handeye_cli.app.touch_options import touch_options
from handeye_cli.capture.touch import TouchSettings
from tests.conftest import one_line_error

seen: list[TouchSettings | None] = []


@click.command()
@click.option("--board", type=click.Path(path_type=Path))
@touch_options
def command(board: Path | None, touch: TouchSettings | None) -> None:
    """A command with its own --board, as handeye verify."""
    seen.append(touch)


def run(*args: str):
    seen.clear()
    return CliRunner().invoke(command, list(args))


def test_the_group_builds_one_settings_object():
    res = run("--touch", "--robot", "10.0.0.2", "--source", "sim:rig.yaml", "--board", "b.yaml", "--points", "0,0,0",
              "--points", "30,30,0", "--tip", "0,0,120.5", "--hover-mm", "15", "--speed-mm-s", "20", "--measure")
    assert res.exit_code == 0, res.output
    assert seen == [TouchSettings(robot_host="10.0.0.2", camera_source="sim:rig.yaml", board_file=Path("b.yaml"),
                                  points_mm=((0.0, 0.0, 0.0), (30.0, 30.0, 0.0)), hover_mm=15.0,
                                  tip_mm=(0.0, 0.0, 120.5), speed_mm_s=20.0, yes=False, measure=True)]
    res = run("--touch", "--robot", "h", "--source", "0")
    assert res.exit_code == 0 and seen[0] is not None
    assert (seen[0].board_file, seen[0].hover_mm, seen[0].speed_mm_s, seen[0].points_mm, seen[0].tip_mm) == (
        Path("board.yaml"), 10.0, 50.0, None, None)
    assert run().exit_code == 0 and seen == [None]


def test_options_that_do_not_go_together_are_one_line_exit_2():
    res = run("--robot", "h", "--measure")
    assert res.exit_code == 2
    assert one_line_error(res) == "error: --robot, --measure are options of the touch test: add --touch"
    res = run("--touch", "--robot", "h")
    assert res.exit_code == 2 and "give --robot HOST and --source SOURCE" in one_line_error(res)
    res = run("--touch", "--robot", "h", "--source", "0", "--tip", "1,2")
    assert res.exit_code == 2 and "'1,2' is not X,Y,Z" in res.output


def test_the_miss_is_asked_until_it_is_a_number_of_mm(monkeypatch, capsys):
    from handeye_cli.app.touch_options import terminal_prompts

    prompts = terminal_prompts(TouchSettings(robot_host="h", camera_source="0", board_file=Path("b.yaml"), yes=True))
    for typed, expected in (("1.25\n", 1.25), ("\n", None), ("", None), ("abc\n-2\n0.5\n", 0.5),
                            ("nan\ninf\n-1\n", None)):
        monkeypatch.setattr("sys.stdin", io.StringIO(typed))
        assert prompts.ask_miss("the miss you see, mm") == expected, typed
    assert "'abc' is not a miss in mm (a number >= 0)" in capsys.readouterr().out
    monkeypatch.setattr("sys.stdin", io.StringIO(""))
    prompts.wait("press Enter")  # the end of the input goes on

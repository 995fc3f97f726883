"""``handeye board create``: options of another board type, and boards no printer can make, refused in one line.

The table below is written from each option's help text ("ChArUco, chessboard: ...");
every option given to a board type that does not take it is refused with exit status 2,
and nothing is written.
"""

from __future__ import annotations

import re

import pytest
from click.testing import CliRunner

from handeye_cli.app.cli import main
from tests.conftest import one_line_error

#: a value of each type-specific option, as the user would type it (flags: no value)
OPTION_VALUES = {
    "--squares": "8x6", "--square-mm": "30", "--grid": "6x6", "--pattern": "asymmetric", "--spacing-mm": "20",
    "--diameter-mm": "10", "--white-on-black": None, "--tag-mm": "20", "--tag-spacing": "0.3",
    "--border-bits": "1", "--marker-mm": "10", "--dictionary": "DICT_4X4_50", "--legacy": None,
}
#: the options each type takes, from the help texts
TAKES = {
    "charuco": {"--squares", "--square-mm", "--marker-mm", "--dictionary", "--legacy"},
    "chessboard": {"--squares", "--square-mm"},
    "circles": {"--grid", "--pattern", "--spacing-mm", "--diameter-mm", "--white-on-black"},
    "aprilgrid": {"--grid", "--tag-mm", "--tag-spacing", "--border-bits"},
}
#: a board each type makes from these options
VALID = {
    "charuco": ["--squares", "8x6", "--square-mm", "30"],
    "chessboard": ["--type", "chessboard", "--squares", "8x6", "--square-mm", "30"],
    "circles": ["--type", "circles", "--grid", "6x6", "--spacing-mm", "20"],
    "aprilgrid": ["--type", "aprilgrid", "--grid", "6x6", "--tag-mm", "20"],
}
FOREIGN = [(kind, option) for kind in TAKES for option in OPTION_VALUES if option not in TAKES[kind]]


def create(tmp_path, *args: str, output: str = "board.yaml"):  # type: ignore[no-untyped-def]
    return CliRunner().invoke(main, ["board", "create", *args, "-o", str(tmp_path / output)])


@pytest.mark.parametrize("kind, option", FOREIGN, ids=[f"{k}{o}" for k, o in FOREIGN])
def test_an_option_of_another_board_type_is_refused(tmp_path, kind, option):
    res = create(tmp_path, *VALID[kind], output="without.yaml")  # the same board without the option is made
    assert res.exit_code == 0 and (tmp_path / "without.yaml").is_file(), res.output + res.stderr
    value = OPTION_VALUES[option]
    res = create(tmp_path, *VALID[kind], option, *([] if value is None else [value]))
    assert res.exit_code == 2, res.output
    line = one_line_error(res)
    owners = " or ".join(f"--type {k}" for k in TAKES if option in TAKES[k])
    assert line == f"error: {option} is an option of {owners}, not of --type {kind}: leave it out"
    assert not (tmp_path / "board.yaml").exists()


def test_a_grid_option_without_type_names_the_types_that_take_it(tmp_path):
    res = create(tmp_path, "--grid", "6x6", "--spacing-mm", "20")  # --type circles forgotten
    assert res.exit_code == 2
    assert one_line_error(res).startswith(
        "error: --grid is an option of --type circles or --type aprilgrid, not of --type charuco")


@pytest.mark.parametrize(
    "args, message",
    [
        (["--type", "circles", "--grid", "4x4", "--spacing-mm", "1e-300"],
         "the --type circles options: --spacing-mm is 1e-300 mm, less than the 1 mm"),
        (["--type", "circles", "--grid", "4x4", "--spacing-mm", "20", "--diameter-mm", "0.2"],
         "--diameter-mm is 0.2 mm, less than the 1 mm"),
        (["--squares", "8x6", "--square-mm", "30", "--marker-mm", "1e-300"],
         "the --type charuco options: --marker-mm is 1e-300 mm, less than the 1 mm"),
        (["--type", "aprilgrid", "--grid", "6x6", "--tag-mm", "1e-300"],
         "the --type aprilgrid options: --tag-mm is 1e-300 mm, less than the 1 mm"),
        (["--squares", "10x8", "--square-mm", "500"],
         "would measure 5 x 4 m, more than 4 m a side: not a printable board (check --square-mm and the counts)"),
        (["--type", "aprilgrid", "--grid", "20x20", "--tag-mm", "200"],
         "would measure 5.14 x 5.14 m, more than 4 m a side: not a printable board (check --tag-mm, --tag-spacing"),
    ],
    ids=["spacing_1e-300", "diameter_0.2", "marker_1e-300", "tag_1e-300", "charuco_5m", "aprilgrid_5m"],
)
def test_a_board_no_printer_makes_is_refused(tmp_path, args, message):
    res = create(tmp_path, *args)
    assert res.exit_code == 2, res.output
    assert message in one_line_error(res)
    assert not (tmp_path / "board.yaml").exists()


@pytest.mark.parametrize("kind", list(VALID))
def test_every_flag_a_board_message_names_is_one_its_type_takes(tmp_path, kind):
    # the warnings and refusals name the lengths to change as flags of this board type
    # (main: an AprilGrid's small-cell warning said --square-mm, which an AprilGrid refuses)
    small = create(tmp_path, *VALID[kind][:-1], "2", "--image", str(tmp_path / "page.png"), "--dpi", "72")
    large = create(tmp_path, *VALID[kind][:-1], "300", "--paper", "A4", output="large.yaml")
    named = set(re.findall(r"--[a-z][a-z-]+", small.output + large.output + large.stderr))
    assert large.exit_code == 2 and {"--paper"} < named
    assert named - {"--dpi", "--paper"} <= TAKES[kind], named
    if kind in ("charuco", "aprilgrid"):  # marker cells, whose bits the warning is about
        assert "px per cell" in small.output


@pytest.mark.parametrize("image", [None, "page.pdf", "page.svg"])
def test_a_dpi_without_a_png_page_is_refused(tmp_path, image):
    # it would be ignored: a PDF or SVG page has no pixels, and no page has none either
    page = [] if image is None else ["--image", str(tmp_path / image)]
    res = create(tmp_path, *VALID["charuco"], "--dpi", "150", *page)
    assert res.exit_code == 2, res.output
    assert one_line_error(res) == ("error: --dpi sets the resolution of a PNG page: give --image PAGE.png, "
                                   "or leave --dpi out")
    assert list(tmp_path.iterdir()) == []
    res = create(tmp_path, *VALID["charuco"], "--dpi", "150", "--image", str(tmp_path / "page.png"))
    assert res.exit_code == 0 and "150 dpi" in res.output, res.output

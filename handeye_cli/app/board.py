"""``handeye board``: create a printable board (and its board file); check one image."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import click
from click.core import ParameterSource

from handeye_cli.app.advice import cli_words
from handeye_cli.app.common import FiniteFloat, handle_errors
from handeye_cli.core.errors import BoardFileError, UsageError

POSITIVE_MM = FiniteFloat(0.0, open_min=True, unit="mm")


#: The options of each board type (click's parameter names), and the board-file key each
#: gives its value to as it is (None: parsed into other keys). An option of another type
#: is refused, and a message about one of these keys names its option instead.
TYPE_OPTIONS: dict[str, dict[str, str | None]] = {
    "charuco": {"squares": None, "square_mm": "square_length_mm", "marker_mm": "marker_length_mm",
                "dictionary": None, "legacy": "legacy_pattern"},
    "chessboard": {"squares": None, "square_mm": "square_length_mm"},
    "circles": {"grid": None, "pattern": "pattern", "spacing_mm": "spacing_mm", "diameter_mm": "diameter_mm",
                "white_on_black": "white_on_black"},
    "aprilgrid": {"grid": None, "tag_mm": "tagSize_mm", "tag_spacing": "tagSpacing", "border_bits": "border_bits"},
}
BOARD_TYPES = tuple(TYPE_OPTIONS)
_TYPE_NAMES = {"charuco": "ChArUco", "chessboard": "chessboard", "circles": "circles", "aprilgrid": "AprilGrid"}


def _for_types(option: str, text: str) -> str:
    """The help of a board type's option: the types that take it, then ``text``."""
    names = ", ".join(_TYPE_NAMES[kind] for kind, options in TYPE_OPTIONS.items() if option in options)
    return f"{names[:1].upper()}{names[1:]}: {text}"


def _flag(option: str) -> str:
    return "--" + option.replace("_", "-")


def _refuse_other_types_options(ctx: click.Context, kind: str) -> None:
    """Refuse an option given on the command line that belongs to other board types than ``kind``."""
    for option in dict.fromkeys(o for options in TYPE_OPTIONS.values() for o in options):
        source = ctx.get_parameter_source(option)
        if option in TYPE_OPTIONS[kind] or source in (None, ParameterSource.DEFAULT, ParameterSource.DEFAULT_MAP):
            continue
        owners = " or ".join(f"--type {t}" for t, options in TYPE_OPTIONS.items() if option in options)
        raise UsageError(f"{_flag(option)} is an option of {owners}, not of --type {kind}: leave it out")


def _squares(value: str) -> tuple[int, int]:
    try:
        x, y = (int(v) for v in value.lower().split("x"))
    except ValueError as err:
        raise UsageError(f"--squares: expected COLUMNSxROWS such as 8x6, got {value!r}") from err
    if x < 2 or y < 2:
        raise UsageError(f"--squares: a board needs at least 2x2 squares, got {value}")
    from handeye_cli.vision.targets.base import MAX_BOARD_CORNERS, MAX_BOARD_SQUARES_PER_SIDE

    if max(x, y) > MAX_BOARD_SQUARES_PER_SIDE or (x - 1) * (y - 1) > MAX_BOARD_CORNERS:
        raise UsageError(f"--squares {value}: at most {MAX_BOARD_SQUARES_PER_SIDE} squares a side and "
                         f"{MAX_BOARD_CORNERS} inner corners")
    return x, y


def parse_dictionary(value: str) -> str | dict[str, object]:
    """``--dictionary`` as a board file's ``dictionary``: a predefined name,
    ``generate:MARKERS:BITS[:SEED]`` or ``file:PATH`` (the path made absolute)."""
    from handeye_cli.vision.targets.charuco import check_generated_dictionary

    if value.startswith("generate:"):
        parts = value.split(":")[1:]
        try:
            nums = [int(p) for p in parts]
        except ValueError:
            nums = []
        if len(nums) not in (2, 3):
            raise UsageError(f"--dictionary {value!r}: expected generate:MARKERS:BITS[:SEED] such as generate:30:5:42")
        seed = nums[2] if len(nums) == 3 else 0
        try:
            check_generated_dictionary(nums[0], nums[1], seed, "--dictionary generate")
        except BoardFileError as err:
            raise UsageError(str(err)) from err
        return {"generate": {"markers": nums[0], "bits": nums[1], "seed": seed}}
    if value.startswith("file:"):
        path = Path(value[5:])
        if not path.is_file():
            raise UsageError(f"--dictionary {value!r}: dictionary file {path} does not exist")
        return {"file": str(path.resolve())}
    return value


@click.group()
def board() -> None:
    """Create printable calibration boards and check board images."""


def _grid(value: str | None, kind: str) -> tuple[int, int]:
    what = "circles" if kind == "circles" else "tags"
    if value is None:
        raise UsageError(f"--type {kind} needs --grid COLUMNSxROWS ({what} along x and y), e.g. --grid 6x6")
    try:
        x, y = (int(v) for v in value.lower().split("x"))
    except ValueError as err:
        raise UsageError(f"--grid: expected COLUMNSxROWS ({what} along x and y) such as 6x6, got {value!r}") from err
    return x, y


def _board_data(kind: str, values: dict[str, Any]) -> dict[str, Any]:
    """The board-file mapping of ``kind`` that the options ``values`` (by parameter name) describe."""
    given = {key: values[option] for option, key in TYPE_OPTIONS[kind].items()
             if key is not None and values[option] is not None}
    if kind == "circles":
        cols, rows = _grid(values["grid"], kind)
        if values["spacing_mm"] is None:
            raise UsageError("--type circles needs --spacing-mm MM (between neighbouring centres), e.g. 25")
        return {"type": "circles", "circles_x": cols, "circles_y": rows, **given}
    if kind == "aprilgrid":
        cols, rows = _grid(values["grid"], kind)
        if values["tag_mm"] is None:
            raise UsageError("--type aprilgrid needs --tag-mm MM (a tag's black square), e.g. 30")
        return {"type": "aprilgrid", "target_type": "aprilgrid", "tagCols": cols, "tagRows": rows, **given}
    square_mm = values["square_mm"]
    if values["squares"] is None or square_mm is None:
        raise UsageError("--squares COLUMNSxROWS and --square-mm MM are required, e.g. --squares 8x6 --square-mm 30")
    sx, sy = _squares(values["squares"])
    if kind == "chessboard":
        return {"type": "chessboard", "inner_corners_x": sx - 1, "inner_corners_y": sy - 1, **given}
    marker = values["marker_mm"] if values["marker_mm"] is not None else round(0.75 * square_mm, 1)
    if not 0 < marker < square_mm:
        raise UsageError(f"--marker-mm must be positive and smaller than --square-mm ({square_mm:g}), got {marker:g}")
    return {"type": "charuco", "squares_x": sx, "squares_y": sy, **given, "marker_length_mm": marker,
            "dictionary": parse_dictionary(values["dictionary"])}


def _board_from_options(kind: str, values: dict[str, Any]):  # type: ignore[no-untyped-def]
    """The board the options describe, checked as a board file is (its bounds: io/board_file.py)."""
    from handeye_cli.io.board_file import board_from_mapping

    data = _board_data(kind, values)
    try:
        return board_from_mapping(data, f"the --type {kind} options")
    except BoardFileError as err:
        message = str(err)
        for option, key in TYPE_OPTIONS[kind].items():
            if key is not None:
                message = message.replace(f"'{key}'", _flag(option))
        raise UsageError(message) from err


@board.command()
@click.option("--type", "kind", default="charuco", show_default=True, metavar="|".join(BOARD_TYPES))
@click.option("--squares", help=_for_types("squares", "squares along x and y (columns x rows), e.g. 8x6."))
@click.option("--square-mm", type=POSITIVE_MM, help=_for_types("square_mm", "side of a square, millimetres."))
@click.option("--grid", help=_for_types("grid", "circles or tags along x and y (columns x rows), e.g. 6x6."))
@click.option("--pattern", type=click.Choice(["symmetric", "asymmetric"]), default="symmetric", show_default=True,
              help=_for_types("pattern", "OpenCV's symmetric grid or asymmetric grid (every other row shifted)."))
@click.option("--spacing-mm", type=POSITIVE_MM,
              help=_for_types("spacing_mm", "between neighbouring centres (asymmetric: rows)."))
@click.option("--diameter-mm", type=POSITIVE_MM,
              help=_for_types("diameter_mm", "circle diameter (default: half the spacing)."))
@click.option("--white-on-black", is_flag=True, help=_for_types("white_on_black", "white circles on a black area."))
@click.option("--tag-mm", type=POSITIVE_MM,
              help=_for_types("tag_mm", "side of a tag's black square (Kalibr's tagSize)."))
@click.option("--tag-spacing", type=float, default=0.3, show_default=True,
              help=_for_types("tag_spacing", "gap between tags as a fraction of the tag (Kalibr's tagSpacing)."))
@click.option("--border-bits", type=click.IntRange(1, 2), default=2, show_default=True,
              help=_for_types("border_bits", "black border of the tags, bits (Kalibr prints 2)."))
@click.option("--marker-mm", type=POSITIVE_MM,
              help=_for_types("marker_mm", "side of a marker, millimetres (default: 0.75 x square)."))
@click.option("--dictionary", default="DICT_5X5_100", show_default=True,
              help=_for_types("dictionary", "a cv2.aruco name, generate:MARKERS:BITS[:SEED] or file:PATH."))
@click.option("--legacy", is_flag=True,
              help=_for_types("legacy", "the pattern of OpenCV < 4.6 (differs for an even number of rows)."))
@click.option("-o", "--output", type=click.Path(path_type=Path), default=Path("board.yaml"), show_default=True,
              help="Board file to write.")
@click.option("--image", type=click.Path(path_type=Path), help="Printable page to write: .png, .svg or .pdf.")
@click.option("--dpi", type=int, default=300, show_default=True, help="Resolution of a PNG page (72-600).")
@click.option("--paper", metavar="A4|A3|letter", help="Paper size (default: A4, or A3 when the board does not fit A4).")
@click.option("--force", is_flag=True, help="Replace an existing board file or page (by default they are kept).")
@click.pass_context
@handle_errors
def create(ctx: click.Context, kind: str, output: Path, image: Path | None, dpi: int, paper: str | None, force: bool,
           **values: Any) -> None:
    """Write a board file and a printable page of the board at exact scale.

    The page carries a scale bar of a stated length: measure it after printing to
    check that nothing scaled the page. Print PDFs and PNGs at "actual size".
    """
    from handeye_cli.io.atomic import refuse_overwriting_inputs
    from handeye_cli.io.board_page import PAPER_SIZES_MM
    from handeye_cli.pipeline.board import create_board

    if kind not in BOARD_TYPES:
        raise UsageError(f"--type must be one of {', '.join(BOARD_TYPES)}, got {kind!r}")
    _refuse_other_types_options(ctx, kind)
    if ctx.get_parameter_source("dpi") is click.core.ParameterSource.COMMANDLINE and (
            image is None or image.suffix.lower() != ".png"):
        raise UsageError("--dpi sets the resolution of a PNG page: give --image PAGE.png, or leave --dpi out")
    if paper is not None:
        names = {name.lower(): name for name in PAPER_SIZES_MM}
        if paper.lower() not in names:
            raise UsageError(f"--paper must be one of {', '.join(PAPER_SIZES_MM)}, got {paper!r}")
        paper = names[paper.lower()]
    dictionary = values["dictionary"]
    dictionary_file = Path(dictionary[5:]) if kind == "charuco" and dictionary.startswith("file:") else None
    refuse_overwriting_inputs([("-o", output), ("--image", image)], [dictionary_file])
    if not force:
        for option, path in (("-o", output), ("--image", image)):
            if path is not None and path.exists():
                raise UsageError(f"{option} {path} exists: a board file describes a printed board, so it is not "
                                 "replaced silently; choose another name or pass --force")
    board_obj = _board_from_options(kind, values)
    created = create_board(board_obj, output, image, paper, dpi)
    _report_created(board_obj, output, image, created)


def _report_created(board_obj, output: Path, image: Path | None, created) -> None:  # type: ignore[no-untyped-def]
    from handeye_cli.io.board_page import page_pixels

    layout = created.layout
    click.echo(f"wrote {output}: {board_obj.describe()}")
    if image is not None:
        w_mm, h_mm = board_obj.size_m[0] * 1000, board_obj.size_m[1] * 1000
        page = f"{layout.paper} {'landscape' if layout.landscape else 'portrait'}"
        if created.dpi is not None:
            w_px, h_px = page_pixels(layout, created.dpi)
            page += f", {created.dpi} dpi ({w_px}x{h_px} px)"
        click.echo(f"wrote {image}: {page}, board {w_mm:.1f} x {h_mm:.1f} mm; print at actual size (no fit to page) "
                   f"and check that the scale bar measures {layout.scale_bar_mm:g} mm")
    for w in created.warnings:
        click.echo(f"warning: {cli_words(w)}")


@board.command()
@click.argument("image", type=click.Path(path_type=Path))
@click.option("--board", "board_file", type=click.Path(path_type=Path),
              help="Board file (default: board.yaml beside IMAGE or in its parent folder).")
@click.option("--camera", type=click.Path(path_type=Path), help="Camera file: also estimate the board pose.")
@click.option("-o", "--output", type=click.Path(path_type=Path), help="Annotated image to write (.png, .jpg).")
@handle_errors
def check(image: Path, board_file: Path | None, camera: Path | None, output: Path | None) -> None:
    """Detect the board in one image: markers and corners found, optional annotated copy."""
    from handeye_cli.core.errors import DetectionError
    from handeye_cli.pipeline.board import check_board_image

    result, board_obj = check_board_image(image, board_file, camera, output)
    lines = result.summary_lines()
    for line in lines[:-1] if result.detection is None else lines:  # the error says why
        click.echo(line)
    if output is not None:
        click.echo(f"wrote {output}")
    if result.detection is None:
        advice = result.why_not_found or ("check that the board file matches the printed board and that the whole "
                                          "board is in view and sharp")
        raise DetectionError(f"{image.name}: {result.reason} ({board_obj.describe()}): {advice}")

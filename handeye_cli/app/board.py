"""``handeye board``: create a printable board (and its board file); check one image."""

from __future__ import annotations

from pathlib import Path

import click

from handeye_cli.app.common import FiniteFloat, handle_errors
from handeye_cli.core.errors import BoardFileError, UsageError

POSITIVE_MM = FiniteFloat(0.0, open_min=True, unit="mm")


def _squares(value: str) -> tuple[int, int]:
    try:
        x, y = (int(v) for v in value.lower().split("x"))
    except ValueError as err:
        raise UsageError(f"--squares: expected COLUMNSxROWS such as 8x6, got {value!r}") from err
    if x < 2 or y < 2:
        raise UsageError(f"--squares: a board needs at least 2x2 squares, got {value}")
    from handeye_cli.vision.board import MAX_BOARD_CORNERS, MAX_BOARD_SQUARES_PER_SIDE

    if max(x, y) > MAX_BOARD_SQUARES_PER_SIDE or (x - 1) * (y - 1) > MAX_BOARD_CORNERS:
        raise UsageError(
            f"--squares {value}: at most {MAX_BOARD_SQUARES_PER_SIDE} squares a side and "
            f"{MAX_BOARD_CORNERS} inner corners"
        )
    return x, y


def parse_dictionary(value: str):  # type: ignore[no-untyped-def]
    """``--dictionary``: a predefined name, ``generate:MARKERS:BITS[:SEED]`` or ``file:PATH``."""
    from handeye_cli.core.board import DictionarySpec
    from handeye_cli.vision.board import check_generated_dictionary

    if value.startswith("generate:"):
        parts = value.split(":")[1:]
        try:
            nums = [int(p) for p in parts]
        except ValueError:
            nums = []
        if len(nums) not in (2, 3):
            raise UsageError(
                f"--dictionary {value!r}: expected generate:MARKERS:BITS[:SEED] such as generate:30:5:42"
            )
        try:
            check_generated_dictionary(nums[0], nums[1], nums[2] if len(nums) == 3 else 0, "--dictionary generate")
        except BoardFileError as err:
            raise UsageError(str(err)) from err
        return DictionarySpec(
            generate_markers=nums[0], generate_bits=nums[1], generate_seed=nums[2] if len(nums) == 3 else 0
        )
    if value.startswith("file:"):
        path = Path(value[5:])
        if not path.is_file():
            raise UsageError(f"--dictionary {value!r}: dictionary file {path} does not exist")
        return DictionarySpec(file=str(path.resolve()))
    return DictionarySpec(name=value)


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


def _grid_board(kind: str, grid: str | None, options: dict[str, object]):  # type: ignore[no-untyped-def]
    """A circle grid or AprilGrid from the options, checked as a board file would be."""
    from handeye_cli.io.board_file import board_from_mapping

    cols, rows = _grid(grid, kind)
    data: dict[str, object]
    if kind == "circles":
        if options["spacing_mm"] is None:
            raise UsageError("--type circles needs --spacing-mm MM (between neighbouring centres), e.g. 25")
        data = {"type": "circles", "pattern": options["pattern"], "circles_x": cols, "circles_y": rows,
                "spacing_mm": options["spacing_mm"], "white_on_black": options["white_on_black"]}
        if options["diameter_mm"] is not None:
            data["diameter_mm"] = options["diameter_mm"]
    else:
        if options["tag_mm"] is None:
            raise UsageError("--type aprilgrid needs --tag-mm MM (a tag's black square), e.g. 30")
        data = {"target_type": "aprilgrid", "tagCols": cols, "tagRows": rows, "tagSize": options["tag_mm"] / 1000.0,
                "tagSpacing": options["tag_spacing"], "border_bits": options["border_bits"]}
    try:
        return board_from_mapping(data, "the --type " + kind + " options")
    except BoardFileError as err:
        raise UsageError(str(err)) from err


BOARD_TYPES = ("charuco", "chessboard", "circles", "aprilgrid")


@board.command()
@click.option("--type", "kind", default="charuco", show_default=True, metavar="|".join(BOARD_TYPES))
@click.option("--squares", help="ChArUco, chessboard: squares along x and y (columns x rows), e.g. 8x6.")
@click.option("--square-mm", type=POSITIVE_MM, help="ChArUco, chessboard: side of a square, millimetres.")
@click.option("--grid", help="Circles, AprilGrid: circles or tags along x and y (columns x rows), e.g. 6x6.")
@click.option("--pattern", type=click.Choice(["symmetric", "asymmetric"]), default="symmetric", show_default=True,
              help="Circles: OpenCV's symmetric grid or asymmetric grid (every other row shifted).")
@click.option("--spacing-mm", type=POSITIVE_MM, help="Circles: between neighbouring centres (asymmetric: rows).")
@click.option("--diameter-mm", type=POSITIVE_MM, help="Circles: circle diameter (default: half the spacing).")
@click.option("--white-on-black", is_flag=True, help="Circles: white circles on a black area.")
@click.option("--tag-mm", type=POSITIVE_MM, help="AprilGrid: side of a tag's black square (Kalibr's tagSize).")
@click.option("--tag-spacing", type=float, default=0.3, show_default=True,
              help="AprilGrid: gap between tags as a fraction of the tag (Kalibr's tagSpacing).")
@click.option("--border-bits", type=click.IntRange(1, 2), default=2, show_default=True,
              help="AprilGrid: black border of the tags, bits (Kalibr prints 2).")
@click.option("--marker-mm", type=POSITIVE_MM, help="ChArUco: side of a marker, millimetres (default: 0.75 x square).")
@click.option(
    "--dictionary",
    default="DICT_5X5_100",
    show_default=True,
    help="ChArUco: a cv2.aruco name, generate:MARKERS:BITS[:SEED] or file:PATH.",
)
@click.option(
    "--legacy", is_flag=True, help="ChArUco: the pattern of OpenCV < 4.6 (differs for an even number of rows)."
)
@click.option(
    "-o",
    "--output",
    type=click.Path(path_type=Path),
    default=Path("board.yaml"),
    show_default=True,
    help="Board file to write.",
)
@click.option("--image", type=click.Path(path_type=Path), help="Printable page to write: .png, .svg or .pdf.")
@click.option("--dpi", type=int, default=300, show_default=True, help="Resolution of a PNG page (72-600).")
@click.option("--paper", metavar="A4|A3|letter", help="Paper size (default: A4, or A3 when the board does not fit A4).")
@click.option("--force", is_flag=True, help="Replace an existing board file or page (by default they are kept).")
@handle_errors
def create(
    kind: str,
    squares: str | None,
    square_mm: float | None,
    grid: str | None,
    pattern: str,
    spacing_mm: float | None,
    diameter_mm: float | None,
    white_on_black: bool,
    tag_mm: float | None,
    tag_spacing: float,
    border_bits: int,
    marker_mm: float | None,
    dictionary: str,
    legacy: bool,
    output: Path,
    image: Path | None,
    dpi: int,
    paper: str | None,
    force: bool,
) -> None:
    """Write a board file and a printable page of the board at exact scale.

    The page carries a scale bar of a stated length: measure it after printing to
    check that nothing scaled the page. Print PDFs and PNGs at "actual size".
    """
    from handeye_cli.core.board import Board, CharucoBoard, Chessboard
    from handeye_cli.io.atomic import refuse_overwriting_inputs
    from handeye_cli.io.board_page import PAPER_SIZES_MM
    from handeye_cli.pipeline.board import create_board
    from handeye_cli.vision.board import cv_charuco_board

    if kind not in BOARD_TYPES:
        raise UsageError(f"--type must be one of {', '.join(BOARD_TYPES)}, got {kind!r}")
    if paper is not None:
        names = {name.lower(): name for name in PAPER_SIZES_MM}
        if paper.lower() not in names:
            raise UsageError(f"--paper must be one of {', '.join(PAPER_SIZES_MM)}, got {paper!r}")
        paper = names[paper.lower()]
    dictionary_file = Path(dictionary[5:]) if dictionary.startswith("file:") else None
    refuse_overwriting_inputs([("-o", output), ("--image", image)], [dictionary_file])
    if not force:
        for option, path in (("-o", output), ("--image", image)):
            if path is not None and path.exists():
                raise UsageError(
                    f"{option} {path} exists: a board file describes a printed board, so it is not replaced "
                    "silently; choose another name or pass --force"
                )
    board_obj: Board
    if kind in ("circles", "aprilgrid"):
        board_obj = _grid_board(kind, grid, {
            "pattern": pattern, "spacing_mm": spacing_mm, "diameter_mm": diameter_mm,
            "white_on_black": white_on_black, "tag_mm": tag_mm, "tag_spacing": tag_spacing,
            "border_bits": border_bits,
        })
        created = create_board(board_obj, output, image, paper, dpi)
        _report_created(board_obj, output, image, created)
        return
    if squares is None or square_mm is None:
        raise UsageError("--squares COLUMNSxROWS and --square-mm MM are required, e.g. --squares 8x6 --square-mm 30")
    sx, sy = _squares(squares)
    if not 1.0 <= square_mm <= 1000.0:
        raise UsageError(f"--square-mm must be between 1 and 1000 mm, got {square_mm:g}")
    if kind == "chessboard":
        board_obj = Chessboard(sx - 1, sy - 1, square_mm / 1000.0)
    else:
        marker = marker_mm if marker_mm is not None else round(0.75 * square_mm, 1)
        if not 0 < marker < square_mm:
            raise UsageError(
                f"--marker-mm must be positive and smaller than --square-mm ({square_mm:g}), got {marker:g}"
            )
        board_obj = CharucoBoard(sx, sy, square_mm / 1000.0, marker / 1000.0, parse_dictionary(dictionary), legacy)
        try:
            cv_charuco_board(board_obj)
        except BoardFileError as err:
            raise UsageError(f"--dictionary: {err}") from err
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
        click.echo(
            f"wrote {image}: {page}, board {w_mm:.1f} x {h_mm:.1f} mm; print at actual size (no fit to page) "
            f"and check that the scale bar measures {layout.scale_bar_mm:g} mm"
        )
    for w in created.warnings:
        click.echo(f"warning: {w}")


@board.command()
@click.argument("image", type=click.Path(path_type=Path))
@click.option(
    "--board",
    "board_file",
    type=click.Path(path_type=Path),
    help="Board file (default: board.yaml beside IMAGE or in its parent folder).",
)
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
        raise DetectionError(
            f"{image.name}: {result.reason} ({board_obj.describe()}): check that the board file matches the "
            "printed board and that the whole board is in view and sharp"
        )

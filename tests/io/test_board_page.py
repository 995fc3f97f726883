"""``handeye board create`` / ``check``: printable pages at exact scale, detected back."""

from __future__ import annotations

import re
import zlib

import cv2
import numpy as np
import pytest
import yaml
from click.testing import CliRunner

from handeye_cli.app.board import board as board_group
from handeye_cli.core.camera import CameraIntrinsics
from handeye_cli.core.errors import UsageError
from handeye_cli.core.geometry import transform_difference, transform_from_pose_rotvec
from handeye_cli.io.board_file import load_board
from handeye_cli.io.board_page import (
    MM_PER_INCH,
    PageLayout,
    Rect,
    layout_page,
    pdf_bytes,
    png_dpi,
    rasterize,
    svg_text,
)
from handeye_cli.pipeline.board import create_board
from handeye_cli.pipeline.simulate import default_camera
from handeye_cli.vision.board_check import check_image
from handeye_cli.vision.detect import BoardDetector, estimate_target2cam
from handeye_cli.vision.render import RenderStyle, render_view
from handeye_cli.vision.targets import CharucoBoard, Chessboard, DictionarySpec, board_texture

from ..conftest import one_line_error

BOARD = CharucoBoard(8, 6, 0.030, 0.022, DictionarySpec(name="DICT_5X5_100"))


def run(*args) -> CliRunner.invoke:
    return CliRunner().invoke(board_group, [str(a) for a in args])




@pytest.mark.parametrize(
    "board, pps",
    [
        (BOARD, 105),  # 22/30 markers with 7 cells: 105 px/square puts every edge on a pixel edge
        (CharucoBoard(8, 6, 0.030, 0.022, DictionarySpec(name="DICT_5X5_100"), legacy_pattern=True), 105),
        (CharucoBoard(5, 5, 0.040, 0.030, DictionarySpec(generate_markers=12, generate_bits=4, generate_seed=3)), 120),
        (Chessboard(9, 6, 0.025), 40),
    ],
)
def test_black_rectangles_are_opencvs_board(board, pps):
    """Rasterised at a resolution where OpenCV has no rounding to do, the page geometry is OpenCV's board."""
    w_m, h_m = board.size_m
    rects = [Rect(a * 1e3, b * 1e3, (c - a) * 1e3, (d - b) * 1e3) for a, b, c, d in board.black_rects_m()]
    layout = PageLayout("A4", (w_m * 1e3, h_m * 1e3), board, (0.0, 0.0), rects, [], 0.0, (0.0, 0.0))
    dpi = pps / (board.square_length * 1e3) * MM_PER_INCH
    ours = rasterize(layout, dpi)
    np.testing.assert_array_equal(ours, board_texture(board, pps))


def corner_pixels_expected(layout: PageLayout, object_points: np.ndarray, dpi: float) -> np.ndarray:
    """Page-raster pixel coordinates (OpenCV: pixel centres at integers) of target-frame points."""
    mm = np.asarray(layout.board_origin_mm) + object_points[:, :2] * 1e3
    return mm * dpi / MM_PER_INCH - 0.5


def test_png_page_is_detected_back_at_the_intended_scale(tmp_path):
    png = tmp_path / "board.png"
    created = create_board(BOARD, tmp_path / "board.yaml", png, paper="A4", dpi=150)
    data = png.read_bytes()
    # pHYs holds whole pixels per metre: 5906 px/m = 150.012 dpi (0.008% off, 2.5 um on 30 mm)
    assert png_dpi(data) == pytest.approx(150.0, rel=1e-4)
    page = cv2.imread(str(png), cv2.IMREAD_GRAYSCALE)
    layout = created.layout
    assert layout.landscape and layout.paper == "A4"
    assert page.shape == (round(210 / MM_PER_INCH * 150), round(297 / MM_PER_INCH * 150))
    check = check_image(png, load_board(tmp_path / "board.yaml"))
    assert check.markers_found == check.markers_total == 24
    assert check.corners_found == BOARD.corner_count == 35
    det = check.detection
    expected = corner_pixels_expected(layout, det.object_points, 150)
    err = np.linalg.norm(det.image_points - expected, axis=1)
    # measured max 0.11 px, mean offset 0.01 px: cornerSubPix locks slightly onto the pixel
    # grid of a perfectly sharp raster, depending on where the corner falls inside a pixel
    assert err.max() < 0.15 and np.abs((det.image_points - expected).mean(axis=0)).max() < 0.03, err.max()
    # a slightly blurred copy (as a print photographed) removes the locking: measured max 0.033 px
    blurred = tmp_path / "blurred.png"
    cv2.imwrite(str(blurred), cv2.GaussianBlur(page, (0, 0), 1.0))
    det_b = check_image(blurred, BOARD).detection
    assert np.linalg.norm(det_b.image_points - expected, axis=1).max() < 0.05
    # pixel pitch from the detected corners alone: least-squares px per mm against 150 / 25.4
    d_obj = (det.object_points[1:, :2] - det.object_points[0, :2]) * 1e3
    d_img = det.image_points[1:] - det.image_points[0]
    px_per_mm = float(np.sum(d_obj * d_img) / np.sum(d_obj * d_obj))
    assert px_per_mm == pytest.approx(150 / MM_PER_INCH, rel=2e-4)


def test_printed_page_seen_by_a_camera_gives_the_true_board_pose(tmp_path):
    """The PNG page, photographed through render_view, yields the board pose of the board file."""
    dpi = 150
    created = create_board(BOARD, tmp_path / "board.yaml", tmp_path / "board.png", paper="A4", dpi=dpi)
    page = cv2.imread(str(tmp_path / "board.png"), cv2.IMREAD_GRAYSCALE)
    extent_m = (page.shape[1] * MM_PER_INCH / dpi / 1e3, page.shape[0] * MM_PER_INCH / dpi / 1e3)
    origin_m = tuple(-v / 1e3 for v in created.layout.board_origin_mm)  # page corner in the target frame
    camera = default_camera((960, 720))
    target2cam = transform_from_pose_rotvec([-0.11, -0.07, 0.52, 0.35, -0.25, 0.1])
    image = render_view(page, extent_m, target2cam,
                        CameraIntrinsics(camera.camera_matrix, camera.dist_coeffs, (960, 720)),
                        np.random.default_rng(2), RenderStyle(texture_origin_m=origin_m))
    outcome = BoardDetector(BOARD).detect(image, "view.png")
    assert outcome.detection is not None and len(outcome.detection.corner_ids) == 35
    pose, rms = estimate_target2cam(outcome.detection, camera)
    dt, dr = transform_difference(pose, target2cam)
    # a 240 mm board at 0.52 m, sensor noise 2 grey levels: PnP lands within ~0.2 mm / 0.02 deg
    assert dt * 1e3 < 0.5 and np.rad2deg(dr) < 0.05, (dt * 1e3, np.rad2deg(dr))
    assert rms < 0.2


def test_svg_page_geometry_in_millimetres(tmp_path):
    layout = layout_page(BOARD, "A4")
    text = svg_text(layout)
    assert 'width="297mm" height="210mm" viewBox="0 0 297 210"' in text
    d = re.search(r'<path fill="#000" fill-rule="nonzero" d="([^"]+)"', text).group(1)
    rects = [tuple(float(v) for v in m) for m in re.findall(r"M([\d.]+) ([\d.]+)h([\d.]+)v([\d.]+)h-[\d.]+z", d)]
    assert len(rects) == len(layout.rects)
    got = np.array(rects)
    want = np.array([(r.x_mm, r.y_mm, r.w_mm, r.h_mm) for r in layout.rects])
    np.testing.assert_allclose(got, want, atol=1e-4)
    assert ">100 mm<" in text  # the scale bar's nominal length is printed on the page
    bar = max(layout.rects, key=lambda r: r.w_mm)
    assert bar.w_mm == pytest.approx(100.0)


def parse_pdf(data: bytes) -> tuple[dict[int, bytes], bytes]:
    """Objects by number (checked against the xref table) and the decompressed page content."""
    start = int(re.search(rb"startxref\n(\d+)\n%%EOF", data).group(1))
    assert data[start : start + 4] == b"xref"
    entries = re.findall(rb"(\d{10}) (\d{5}) n \n", data[start:])
    objects = {}
    for k, (offset, _) in enumerate(entries, start=1):
        off = int(offset)
        assert data[off:].startswith(f"{k} 0 obj".encode())
        objects[k] = data[off : data.index(b"endobj", off)]
    content = next(o for o in objects.values() if b"/FlateDecode" in o)
    raw = content[content.index(b"stream\n") + 7 : content.rindex(b"\nendstream")]
    return objects, zlib.decompress(raw)


def test_pdf_page_is_the_paper_with_the_board_at_scale():
    layout = layout_page(BOARD, "A4")
    data = pdf_bytes(layout)
    assert data.startswith(b"%PDF-1.4")
    objects, content = parse_pdf(data)
    page = next(o for o in objects.values() if b"/Type /Page " in o)
    box = [float(v) for v in re.search(rb"/MediaBox \[([^\]]+)\]", page).group(1).split()]
    assert box == pytest.approx([0, 0, 297 / MM_PER_INCH * 72, 210 / MM_PER_INCH * 72], abs=1e-3)  # A4 landscape, pt
    assert b"/PrintScaling /None" in objects[1]
    text = content.decode("latin-1")
    a, b, c, d, e, _ = (float(v) for v in re.match(r"(\S+) (\S+) (\S+) (\S+) (\S+) (\S+) cm", text).groups())
    assert (a, b, c, e) == pytest.approx((72 / MM_PER_INCH, 0, 0, 0)) and d == pytest.approx(-a)
    rects = np.array([[float(v) for v in m] for m in re.findall(r"^(\S+) (\S+) (\S+) (\S+) re$", text, re.MULTILINE)])
    want = np.array([(r.x_mm, r.y_mm, r.w_mm, r.h_mm) for r in layout.rects])
    np.testing.assert_allclose(rects, want, atol=1e-4)
    # a square's side in points after the page transform: 30 mm = 85.039 pt
    sq = next(r for r in layout.rects if r.w_mm == pytest.approx(30.0) and r.h_mm == pytest.approx(30.0))
    assert sq.w_mm * a == pytest.approx(30 / 25.4 * 72)
    assert "(100 mm) Tj" in text


def test_cli_create_writes_board_file_and_page(tmp_path):
    res = run(
        "create",
        "--squares",
        "8x6",
        "--square-mm",
        30,
        "--marker-mm",
        22,
        "--dictionary",
        "DICT_5X5_100",
        "-o",
        tmp_path / "board.yaml",
        "--image",
        tmp_path / "board.pdf",
        "--paper",
        "A4",
    )
    assert res.exit_code == 0, res.output + res.stderr
    assert load_board(tmp_path / "board.yaml") == BOARD
    assert (tmp_path / "board.pdf").read_bytes().startswith(b"%PDF")
    assert "A4 landscape" in res.output and "scale bar measures 100 mm" in res.output
    res = run(
        "create",
        "--type",
        "chessboard",
        "--squares",
        "10x7",
        "--square-mm",
        25,
        "-o",
        tmp_path / "chess.yaml",
        "--image",
        tmp_path / "chess.svg",
    )
    assert res.exit_code == 0, res.output + res.stderr
    assert load_board(tmp_path / "chess.yaml") == Chessboard(9, 6, 0.025)
    create_board(Chessboard(9, 6, 0.025), None, tmp_path / "chess.png", dpi=72)
    check = check_image(tmp_path / "chess.png", Chessboard(9, 6, 0.025))
    assert check.corners_found == 54 and check.markers_total is None
    res = run("create", "--square-mm", 30)
    assert res.exit_code == 2 and "--squares COLUMNSxROWS and --square-mm MM are required" in one_line_error(res)


def test_custom_and_file_dictionaries(tmp_path):
    res = run(
        "create",
        "--squares",
        "6x5",
        "--square-mm",
        30,
        "--dictionary",
        "generate:30:5:42",
        "-o",
        tmp_path / "gen.yaml",
        "--image",
        tmp_path / "gen.png",
        "--dpi",
        100,
    )
    assert res.exit_code == 0, res.output + res.stderr
    data = yaml.safe_load((tmp_path / "gen.yaml").read_text())
    assert data["dictionary"] == {"generate": {"markers": 30, "bits": 5, "seed": 42}}
    check = check_image(tmp_path / "gen.png", load_board(tmp_path / "gen.yaml"))
    assert check.markers_found == check.markers_total == 15 and check.corners_found == 20
    # a dictionary file, named relative to the board file so the folder can move
    (tmp_path / "sub").mkdir()
    ref = cv2.aruco.extendDictionary(16, 4, randomSeed=9)
    fs = cv2.FileStorage(str(tmp_path / "sub" / "dict.yaml"), cv2.FILE_STORAGE_WRITE)
    ref.writeDictionary(fs)
    fs.release()
    res = run(
        "create",
        "--squares",
        "5x5",
        "--square-mm",
        30,
        "--dictionary",
        f"file:{tmp_path / 'sub' / 'dict.yaml'}",
        "-o",
        tmp_path / "sub" / "file.yaml",
        "--image",
        tmp_path / "file.png",
        "--dpi",
        100,
    )
    assert res.exit_code == 0, res.output + res.stderr
    assert yaml.safe_load((tmp_path / "sub" / "file.yaml").read_text())["dictionary"] == {"file": "dict.yaml"}
    check = check_image(tmp_path / "file.png", load_board(tmp_path / "sub" / "file.yaml"))
    assert check.markers_found == check.markers_total == 12


def test_custom_dictionary_round_trips_through_create_simulate_and_solve(tmp_path):
    from handeye_cli.io.poses import read_robot_csv
    from handeye_cli.pipeline.simulate import SimulateOptions, simulate_session
    from handeye_cli.pipeline.solve import solve_session

    res = run(
        "create",
        "--squares",
        "7x5",
        "--square-mm",
        32,
        "--marker-mm",
        24,
        "--dictionary",
        "generate:30:5:42",
        "-o",
        tmp_path / "board.yaml",
    )
    assert res.exit_code == 0, res.output + res.stderr
    board = load_board(tmp_path / "board.yaml")
    session = tmp_path / "session"
    simulate_session(session, SimulateOptions(n_poses=8, seed=21, image_size=(800, 600)), board=board, jobs=2)
    assert load_board(session / "board.yaml") == board
    from handeye_cli.io.camera_file import load_camera

    result = solve_session(
        session / "images",
        read_robot_csv(session / "robot.csv"),
        board,
        load_camera(session / "camera.yaml"),
        "eye-in-hand",
        jobs=2,
    )
    truth = yaml.safe_load((session / "ground_truth.yaml").read_text())
    dt, dr = transform_difference(result.transform, np.array(truth["transform"]["matrix"]))
    assert len(result.images_used) == 8
    # 8 rendered views, robot noise 0.1 mm / 0.01 deg: as the sample session, well inside 0.5 mm / 0.05 deg
    assert dt * 1e3 < 0.5 and np.rad2deg(dr) < 0.05, (dt * 1e3, np.rad2deg(dr))


def test_board_too_large_for_the_paper_names_the_largest_square(tmp_path):
    res = run(
        "create",
        "--squares",
        "8x6",
        "--square-mm",
        40,
        "--paper",
        "A4",
        "-o",
        tmp_path / "b.yaml",
        "--image",
        tmp_path / "b.png",
    )
    assert res.exit_code == 2
    line = one_line_error(res)
    assert "does not fit A4" in line and "largest square that fits is 30 mm" in line
    assert not (tmp_path / "b.yaml").exists() and not (tmp_path / "b.png").exists()  # nothing half-written
    # without --paper the next paper that fits is used
    layout = layout_page(CharucoBoard(8, 6, 0.040, 0.03, DictionarySpec(name="DICT_5X5_100")))
    assert layout.paper == "A3"
    with pytest.raises(UsageError, match="largest square that fits is"):
        layout_page(CharucoBoard(8, 6, 0.080, 0.06, DictionarySpec(name="DICT_5X5_100")))


@pytest.mark.parametrize(
    "args, exit_code, message",
    [
        (["--dictionary", "DICT_7X7_42"], 2, "unknown ArUco dictionary 'DICT_7X7_42'"),
        (["--dictionary", "generate:30"], 2, "generate:MARKERS:BITS"),
        (["--dictionary", "DICT_4X4_50", "--squares", "12x10", "--square-mm", 15], 2, "needs 60 markers"),
        (["--marker-mm", 30], 2, "smaller than --square-mm"),
        (["--squares", "8by6"], 2, "COLUMNSxROWS"),
        (["--image", "page.tiff"], 2, ".png, .svg or .pdf"),
        (["--image", "page.png", "--dpi", 20], 2, "--dpi must be between"),
        (["--paper", "A5"], 2, "--paper must be one of"),
    ],
)
def test_create_bad_input_is_one_line(tmp_path, monkeypatch, args, exit_code, message):
    monkeypatch.chdir(tmp_path)
    base = {"--squares": "6x4", "--square-mm": 20}
    for k, v in zip(args[::2], args[1::2]):
        base[k] = v
    res = run("create", *[x for kv in base.items() for x in kv], "-o", "b.yaml")
    assert res.exit_code == exit_code
    assert message in one_line_error(res)


def test_check_reports_and_annotates(tmp_path):
    create_board(BOARD, tmp_path / "board.yaml", tmp_path / "board.png", paper="A4", dpi=100)
    res = run("check", tmp_path / "board.png", "-o", tmp_path / "annotated.png")  # board.yaml found beside it
    assert res.exit_code == 0, res.output + res.stderr
    assert "markers: 24 of 24 found" in res.output and "corners: 35 of 35 found" in res.output
    annotated = cv2.imread(str(tmp_path / "annotated.png"))
    page = cv2.imread(str(tmp_path / "board.png"), cv2.IMREAD_GRAYSCALE)
    assert annotated.shape == page.shape + (3,)
    assert np.any(annotated[..., 0] != annotated[..., 2])  # coloured marks drawn on the grey page


def test_check_bad_input(tmp_path):
    from handeye_cli.io.board_file import write_board

    write_board(tmp_path / "board.yaml", BOARD)
    blank = tmp_path / "blank.png"
    cv2.imwrite(str(blank), np.full((480, 640), 200, np.uint8))
    res = run("check", blank, "-o", tmp_path / "ann.png")
    assert res.exit_code == 1
    assert "no board markers found" in one_line_error(res)
    assert (tmp_path / "ann.png").is_file()  # the annotated image is written even so
    res = run("check", tmp_path / "missing.png")
    assert res.exit_code == 2 and "does not exist" in one_line_error(res)
    (tmp_path / "a" / "noboard").mkdir(parents=True)
    cv2.imwrite(str(tmp_path / "a" / "noboard" / "x.png"), np.zeros((10, 10), np.uint8))
    res = run("check", tmp_path / "a" / "noboard" / "x.png")
    assert res.exit_code == 2 and "pass --board FILE" in one_line_error(res)
    (tmp_path / "junk.png").write_bytes(b"not an image")
    res = run("check", tmp_path / "junk.png")
    assert res.exit_code == 1 and "not a readable image" in one_line_error(res)
    res = run("check", blank, "--board", tmp_path / "nope.yaml")
    assert res.exit_code == 2 and "does not exist" in one_line_error(res)

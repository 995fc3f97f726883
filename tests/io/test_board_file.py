import cv2
import pytest

from handeye_cli.core.errors import BoardFileError
from handeye_cli.io.board_file import load_board, write_board
from handeye_cli.vision.targets import AprilGrid, CharucoBoard, Chessboard, CircleGrid
from handeye_cli.vision.targets.charuco import cv_charuco_board, cv_dictionary


def write(tmp_path, text, name="board.yaml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_charuco_round_trip(tmp_path):
    path = write(
        tmp_path,
        "type: charuco\nsquares_x: 8\nsquares_y: 6\nsquare_length: 0.03\nmarker_length: 0.022\n"
        "dictionary: DICT_5X5_100\n",
    )
    board = load_board(path)
    assert isinstance(board, CharucoBoard)
    assert (board.squares_x, board.squares_y) == (8, 6)
    assert board.corner_count == 35
    write_board(tmp_path / "out.yaml", board)
    assert load_board(tmp_path / "out.yaml") == board


def test_millimetre_keys(tmp_path):
    board = load_board(
        write(tmp_path, "type: charuco\nsquares_x: 5\nsquares_y: 7\nsquare_length_mm: 36.195\n"
              "marker_length_mm: 18.256\ndictionary: DICT_6X6_250\n")
    )
    assert board.square_length == pytest.approx(0.036195)


def test_generated_dictionary_is_opencv_extend_dictionary(tmp_path):
    board = load_board(
        write(tmp_path, "type: charuco\nsquares_x: 5\nsquares_y: 6\nsquare_length: 0.04\nmarker_length: 0.03\n"
              "dictionary: {generate: {markers: 17, bits: 5, seed: 42}}\n")
    )
    ours = cv_dictionary(board.dictionary)
    ref = cv2.aruco.extendDictionary(17, 5, randomSeed=42)
    assert (ours.bytesList == ref.bytesList).all()


def test_dictionary_file(tmp_path):
    ref = cv2.aruco.extendDictionary(20, 4, randomSeed=7)
    fs = cv2.FileStorage(str(tmp_path / "dict.yaml"), cv2.FILE_STORAGE_WRITE)
    ref.writeDictionary(fs)
    fs.release()
    board = load_board(
        write(tmp_path, "type: charuco\nsquares_x: 5\nsquares_y: 6\nsquare_length: 0.04\nmarker_length: 0.03\n"
              "dictionary: {file: dict.yaml}\n")
    )
    assert (cv_dictionary(board.dictionary).bytesList == ref.bytesList).all()
    cv_charuco_board(board)


def test_chessboard(tmp_path):
    board = load_board(
        write(tmp_path, "type: chessboard\ninner_corners_x: 9\ninner_corners_y: 6\nsquare_length: 0.025\n")
    )
    assert isinstance(board, Chessboard)
    pts = board.corner_points()
    assert pts.shape == (54, 3)
    assert pts[1, 0] - pts[0, 0] == pytest.approx(0.025)


@pytest.mark.parametrize(
    "text, message",
    [
        (
            "type: charuco\nsquares_x: 8\nsquares_y: 6\n"
            "square_length: 0.03\nmarker_length: 0.022\ndictionary: DICT_NOPE\n",
            "unknown ArUco dictionary 'DICT_NOPE'",
        ),
        (
            "type: charuco\nsquares_x: 8\nsquare_length: 0.03\nmarker_length: 0.022\ndictionary: DICT_5X5_100\n",
            "missing key 'squares_y'",
        ),
        (
            "type: charuco\nsquares_x: 8\nsquares_y: 6\n"
            "square_length: 30\nmarker_length: 22\ndictionary: DICT_5X5_100\n",
            "lengths are in metres",
        ),
        (
            "type: charuco\nsquares_x: 8\nsquares_y: 6\n"
            "square_length: 0.02\nmarker_length: 0.03\ndictionary: DICT_5X5_100\n",
            "must be smaller than",
        ),
        (
            "type: charuco\nsquares_x: 20\nsquares_y: 20\n"
            "square_length: 0.02\nmarker_length: 0.01\ndictionary: DICT_4X4_50\n",
            "needs 200 markers",
        ),
        ("type: hexagons\n", "'type' must be one of charuco, chessboard, circles, aprilgrid"),
        ("type: [unclosed\n", "not valid YAML"),
        ("- a list\n", "expected a YAML mapping"),
        ("type: charuco\nsquares_x: !!python/object/apply:os.system ['true']\n", "not valid YAML"),
    ],
)
def test_bad_board_files(tmp_path, text, message):
    with pytest.raises(BoardFileError, match=message):
        load_board(write(tmp_path, text))


def test_missing_board_file(tmp_path):
    with pytest.raises(BoardFileError, match="does not exist"):
        load_board(tmp_path / "nope.yaml")


# ------------------------------------------------------------------ circle grids and AprilGrids

KALIBR_APRILGRID = """\
target_type: 'aprilgrid' #gridtype
tagCols: 6               #number of apriltags
tagRows: 6               #number of apriltags
tagSize: 0.088           #size of apriltag, edge to edge [m]
tagSpacing: 0.3          #ratio of space between tags to tagSize
"""


def test_kalibr_aprilgrid_file_reads_as_the_same_grid(tmp_path):
    # Kalibr's documented example target (github.com/ethz-asl/kalibr/wiki/calibration-targets)
    board = load_board(write(tmp_path, KALIBR_APRILGRID))
    assert board == AprilGrid(6, 6, 0.088, 0.3, border_bits=2)
    pts = board.corner_points()
    assert pts.shape == (144, 3)
    # gap between tags = tagSize * tagSpacing = 26.4 mm; tag 0's bottom-right to tag 1's bottom-left
    assert pts[4 * 1 + 0, 0] - pts[4 * 0 + 1, 0] == pytest.approx(0.0264)
    # the grid is 6 * 88 + 5 * 26.4 = 660 mm a side
    assert board.size_m == pytest.approx((0.66, 0.66))
    # written back with Kalibr's keys, so Kalibr reads handeye's file
    write_board(tmp_path / "out.yaml", board)
    text = (tmp_path / "out.yaml").read_text()
    for key in ("target_type: aprilgrid", "tagCols: 6", "tagRows: 6", "tagSize: 0.088", "tagSpacing: 0.3"):
        assert key in text
    assert load_board(tmp_path / "out.yaml") == board


def test_shared_circle_grid_board_file_keys(tmp_path):
    # the keys of ../shared/data/rosi_circles_10x10/board.yaml
    text = "type: circles\npattern: symmetric\ncircles_x: 10\ncircles_y: 10\nspacing: 0.0254\n"
    board = load_board(write(tmp_path, text))
    assert board == CircleGrid(10, 10, 0.0254)
    assert board.diameter_m == pytest.approx(0.0127)
    write_board(tmp_path / "out.yaml", board)
    assert load_board(tmp_path / "out.yaml") == board


def test_circle_grid_round_trip_with_every_key(tmp_path):
    board = CircleGrid(4, 11, 0.02, "asymmetric", diameter=0.012, white_on_black=True)
    write_board(tmp_path / "b.yaml", board)
    assert load_board(tmp_path / "b.yaml") == board
    mm = load_board(write(tmp_path, "type: circles\ncircles_x: 7\ncircles_y: 5\nspacing_mm: 30\ndiameter_mm: 12\n"))
    assert mm == CircleGrid(7, 5, 0.03, diameter=0.012)


@pytest.mark.parametrize(
    "text, message",
    [
        ("type: circles\ncircles_x: 7\ncircles_y: 5\n", "missing key 'spacing'"),
        ("type: circles\ncircles_x: 7\ncircles_y: 5\nspacing: 25\n", "lengths are in metres"),
        ("type: circles\npattern: hex\ncircles_x: 7\ncircles_y: 5\nspacing: 0.02\n", "symmetric or asymmetric"),
        ("type: circles\ncircles_x: 7\ncircles_y: 5\nspacing: 0.02\ndiameter: 0.02\n", "smaller than 'spacing'"),
        ("type: circles\ncircles_x: 7\ncircles_y: 5\nspacing: 0.02\nwhite_on_black: 3\n", "true or false"),
        ("type: circles\ncircles_x: 1\ncircles_y: 5\nspacing: 0.02\n", "'circles_x' must be a whole number >= 2"),
        ("type: circles\ncircles_x: 2000\ncircles_y: 2\nspacing: 0.001\n", "more than 1000 squares along a side"),
        ("type: circles\ncircles_x: 200\ncircles_y: 200\nspacing: 0.001\n", "more than the 10000"),
        ("target_type: aprilgrid\ntagCols: 6\ntagRows: 6\ntagSize: 0.088\n", "missing key 'tagSpacing'"),
        ("target_type: aprilgrid\ntagCols: 6\ntagRows: 6\ntagSize: 0.088\ntagSpacing: 26.4\n", "fraction of tagSize"),
        ("target_type: aprilgrid\ntagCols: 30\ntagRows: 30\ntagSize: 0.01\ntagSpacing: 0.3\n", "587 of the"),
        ("target_type: aprilgrid\ntagCols: 6\ntagRows: 6\ntagSize: 88\ntagSpacing: 0.3\n", "lengths are in metres"),
        ("target_type: aprilgrid\ntagCols: 6\ntagRows: 6\ntagSize: 0.08\ntagSpacing: 0.3\nborder_bits: 3\n",
         "'border_bits' must be 1 or 2"),
        ("target_type: checkerboard\ntargetCols: 6\ntargetRows: 7\n", "only 'aprilgrid'"),
    ],
)
def test_bad_grid_board_files_are_one_line(tmp_path, text, message):
    with pytest.raises(BoardFileError, match=message) as info:
        load_board(write(tmp_path, text))
    assert "\n" not in str(info.value)
    assert str(info.value).startswith(str(tmp_path))  # names the file


@pytest.mark.parametrize(
    "text, key, message",
    [
        ("type: circles\ncircles_x: 4\ncircles_y: 4\nspacing: 1.0e-303\n", "spacing",
         "is 1e-303 m, less than the 1 mm"),
        ("type: circles\ncircles_x: 4\ncircles_y: 4\nspacing_mm: 1.0e-300\n", "spacing_mm",
         "is 1e-300 mm, less than the 1 mm"),
        ("type: circles\ncircles_x: 4\ncircles_y: 4\nspacing: 0.02\ndiameter: 0.0005\n", "diameter",
         "is 0.0005 m, less than the 1 mm"),
        ("type: charuco\nsquares_x: 8\nsquares_y: 6\nsquare_length: 0.03\nmarker_length: 0.0001\n"
         "dictionary: DICT_5X5_100\n", "marker_length", "is 0.0001 m, less than the 1 mm"),
        ("type: chessboard\ninner_corners_x: 9\ninner_corners_y: 6\nsquare_length_mm: 0.5\n", "square_length_mm",
         "is 0.5 mm, less than the 1 mm"),
        ("target_type: aprilgrid\ntagCols: 6\ntagRows: 6\ntagSize: 0.0002\ntagSpacing: 0.3\n", "tagSize",
         "is 0.0002 m, less than the 1 mm"),
        ("type: chessboard\ninner_corners_x: 999\ninner_corners_y: 2\nsquare_length: 0.01\n", "square_length",
         "would measure 10 x 0.03 m, more than 4 m a side: not a printable board"),
        ("type: charuco\nsquares_x: 10\nsquares_y: 8\nsquare_length_mm: 500\nmarker_length_mm: 375\n"
         "dictionary: DICT_5X5_100\n", "square_length_mm", "would measure 5 x 4 m, more than 4 m a side"),
        ("type: circles\ncircles_x: 200\ncircles_y: 2\nspacing: 0.05\n", "spacing", "would measure 10.05 x 0.15 m"),
        ("target_type: aprilgrid\ntagCols: 20\ntagRows: 20\ntagSize: 0.2\ntagSpacing: 0.3\n", "tagSize",
         "would measure 5.14 x 5.14 m"),
        ("type: chessboard\ninner_corners_x: 3\ninner_corners_y: 3\nsquare_length_mm: 1500\n", "square_length_mm",
         "is 1500 mm, more than the 1000 mm a length of a printed board can be"),
    ],
    ids=["spacing_1e-303_m", "spacing_mm_1e-300", "diameter", "marker", "chess_square_mm", "tag", "chess_10m",
         "charuco_5m", "circles_10m", "aprilgrid_5m", "square_1500_mm"],
)
def test_board_files_no_printer_makes_are_refused_naming_file_and_key(tmp_path, text, key, message):
    path = write(tmp_path, text)
    with pytest.raises(BoardFileError) as info:
        load_board(path)
    line = str(info.value)
    assert line.startswith(f"{path}: ") and f"'{key}'" in line and message in line and "\n" not in line


def test_a_board_file_no_printer_makes_is_exit_1_from_any_command(tmp_path):
    from click.testing import CliRunner

    from handeye_cli.app.cli import main
    from tests.conftest import one_line_error

    board = write(tmp_path, "type: circles\ncircles_x: 4\ncircles_y: 4\nspacing: 1.0e-303\n")
    image = tmp_path / "image.png"
    image.write_bytes(b"\x89PNG\r\n\x1a\n")  # the board file is read before the image
    res = CliRunner().invoke(main, ["board", "check", str(image), "--board", str(board)])
    assert res.exit_code == 1
    assert one_line_error(res).startswith(f"error: {board}: 'spacing' is 1e-303 m, less than the 1 mm")


def test_aprilgrid_tag_size_in_millimetres(tmp_path):
    board = load_board(write(tmp_path, "target_type: aprilgrid\ntagCols: 6\ntagRows: 5\ntagSize_mm: 40\n"
                                       "tagSpacing: 0.3\n"))
    assert board == AprilGrid(6, 5, 0.04, 0.3)

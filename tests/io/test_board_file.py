import cv2
import pytest

from handeye_cli.core.board import CharucoBoard, Chessboard
from handeye_cli.core.errors import BoardFileError
from handeye_cli.io.board_file import load_board, write_board
from handeye_cli.vision.board import cv_charuco_board, cv_dictionary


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
        ("type: circles\n", "'type' must be 'charuco' or 'chessboard'"),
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

import numpy as np
import pytest

from handeye_cli.core.camera import CameraIntrinsics
from handeye_cli.core.errors import CameraFileError
from handeye_cli.io.camera_file import load_camera, write_camera

K = np.array([[900.0, 0, 640.5], [0, 901.0, 480.25], [0, 0, 1]])


@pytest.mark.parametrize("n_dist", [4, 5, 8, 12, 14])
def test_opencv_round_trip(tmp_path, n_dist):
    cam = CameraIntrinsics(K, np.linspace(-0.1, 0.1, n_dist), (1280, 960))
    write_camera(tmp_path / "cam.yaml", cam)
    back = load_camera(tmp_path / "cam.yaml")
    assert np.allclose(back.camera_matrix, K) and np.allclose(back.dist_coeffs, cam.dist_coeffs)
    assert back.image_size == (1280, 960)


def test_opencv_xml(tmp_path):
    import cv2

    fs = cv2.FileStorage(str(tmp_path / "cam.xml"), cv2.FILE_STORAGE_WRITE)
    fs.write("camera_matrix", K)
    fs.write("distortion_coefficients", np.array([[0.1, -0.2, 0.0, 0.0, 0.05]]))
    fs.release()
    cam = load_camera(tmp_path / "cam.xml")
    assert np.allclose(cam.camera_matrix, K) and cam.dist_coeffs.shape == (5,)


def test_ros_camera_info(tmp_path):
    (tmp_path / "ros.yaml").write_text(
        "image_width: 1280\nimage_height: 960\ncamera_name: cam\ncamera_matrix:\n  rows: 3\n  cols: 3\n"
        "  data: [900.0, 0.0, 640.5, 0.0, 901.0, 480.25, 0.0, 0.0, 1.0]\ndistortion_model: plumb_bob\n"
        "distortion_coefficients:\n  rows: 1\n  cols: 5\n  data: [0.1, -0.2, 0.0, 0.0, 0.05]\n"
    )
    cam = load_camera(tmp_path / "ros.yaml")
    assert np.allclose(cam.camera_matrix, K) and cam.image_size == (1280, 960)


def test_shared_opencv_file_reads():
    from ..conftest import shared_session

    cam = load_camera(shared_session("rosi_charuco") / "camera.yaml")
    assert cam.image_size == (1600, 1200)


@pytest.mark.parametrize(
    "text, message",
    [
        ("camera_matrix:\n  data: [1, 2, 3]\n", "9 numbers"),
        ("image_width: 10\n", "missing 'camera_matrix'"),
        ("camera_matrix:\n  data: [900, 0, 1, 0, 900, 1, 0, 0, 1]\ndistortion_coefficients:\n  data: [1, 2, 3]\n",
         "length 4, 5, 8, 12 or 14"),
        ("camera_matrix:\n  data: [-900, 0, 1, 0, 900, 1, 0, 0, 1]\n", "positive finite focal"),
        ("%YAML:1.0\n---\ncamera_matrix: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: [ 1, 2\n",
         "not a readable OpenCV FileStorage"),
    ],
)
def test_bad_camera_files(tmp_path, text, message):
    (tmp_path / "cam.yaml").write_text(text)
    with pytest.raises(CameraFileError, match=message):
        load_camera(tmp_path / "cam.yaml")


# ------------------------------------------------------------------ physical bounds


def _opencv_text(k: list, d: list, size: tuple[int, int]) -> str:
    def mat(name, values, rows, cols):
        return (f"{name}: !!opencv-matrix\n   rows: {rows}\n   cols: {cols}\n   dt: d\n"
                f"   data: [ {', '.join(repr(float(v)) for v in values)} ]\n")
    return (f"%YAML:1.0\n---\nimage_width: {size[0]}\nimage_height: {size[1]}\n"
            + mat("camera_matrix", k, 3, 3) + mat("distortion_coefficients", d, 1, len(d)))


def _ros_text(k: list, d: list, size: tuple[int, int], model: str = "plumb_bob") -> str:
    return (f"image_width: {size[0]}\nimage_height: {size[1]}\ncamera_name: cam\n"
            f"camera_matrix:\n  rows: 3\n  cols: 3\n  data: {[float(v) for v in k]}\n"
            f"distortion_model: {model}\ndistortion_coefficients:\n  rows: 1\n  cols: {len(d)}\n"
            f"  data: {[float(v) for v in d]}\n")


K9 = K.ravel().tolist()
D5 = [0.1, -0.2, 0.0, 0.0, 0.05]


def _k(index: int, value: float) -> list:
    k = list(K9)
    k[index] = value
    return k


#: (camera_matrix, distortion_coefficients, message): each is no real camera; main read them all
HOSTILE_CAMERAS = [
    (_k(0, 1e308), D5, r"camera_matrix fx is 1e\+308 px, outside \[1, 1e\+06\] px"),
    (_k(4, 5e7), D5, r"camera_matrix fy is 5e\+07 px, outside \[1, 1e\+06\] px"),
    (_k(0, 1e-300), D5, r"camera_matrix fx is 1e-300 px, outside \[1, 1e\+06\] px"),
    (_k(2, 1e308), D5, r"camera_matrix cx is 1e\+308 px, outside \[-1280, 2560\] px"),
    (_k(5, -5000.0), D5, r"camera_matrix cy is -5000 px, outside \[-960, 1920\] px"),
    (_k(1, 2.5), D5, r"camera_matrix has a skew of 2.5"),
    (_k(8, 0.0), D5, r"camera_matrix must be \[\[fx, 0, cx\], \[0, fy, cy\], \[0, 0, 1\]\]"),
    (_k(6, 1e308), D5, r"camera_matrix must be \[\[fx, 0, cx\], \[0, fy, cy\], \[0, 0, 1\]\]"),
    (K9, [1e308] * 5, r"distortion_coefficients k1 is 1e\+308, beyond 1e\+06 by magnitude"),
    (K9, [0.1, -0.2, 0.0, -1e308, 0.05], r"distortion_coefficients p2 is -1e\+308"),
    (K9, [0.1, -0.2, 0.0, 0.0, 0.05, 0.0, 0.0, 3e6], r"distortion_coefficients k6 is 3e\+06"),
    (K9, [0.0] * 12 + [1.6, 0.0], r"distortion_coefficients tau_x is 1.6 rad, beyond 0.785398 rad"),
]


@pytest.mark.filterwarnings("error::RuntimeWarning")
@pytest.mark.parametrize("form", ["opencv", "ros"])
@pytest.mark.parametrize("k, d, message", HOSTILE_CAMERAS)
def test_a_camera_file_beyond_physical_bounds_is_refused_naming_file_and_key(tmp_path, form, k, d, message):
    path = tmp_path / "cam.yaml"
    path.write_text((_opencv_text if form == "opencv" else _ros_text)(k, d, (1280, 960)))
    with pytest.raises(CameraFileError, match=message) as err:
        load_camera(path)
    assert str(err.value).startswith(f"{path}: ") and "\n" not in str(err.value)


def test_a_ros_fisheye_camera_info_is_refused(tmp_path):
    # equidistant's 4 coefficients would be read as (k1, k2, p1, p2) of OpenCV's standard model
    path = tmp_path / "ros.yaml"
    path.write_text(_ros_text(K9, [0.1, 0.01, -0.002, 0.0003], (1280, 960), model="equidistant"))
    with pytest.raises(CameraFileError, match=r"distortion_model 'equidistant' is not one handeye reads"):
        load_camera(path)
    path.write_text(_ros_text(K9, D5 + [0.0, 0.0, 0.0], (1280, 960), model="rational_polynomial"))
    assert load_camera(path).dist_coeffs.shape == (8,)

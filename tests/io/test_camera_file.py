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

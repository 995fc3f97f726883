"""ChArUco detection: time per image and corner error against the renderer's truth, per strategy.

    python benchmarks/detection.py [--session DIR] [--images 30]

On a rendered session (``handeye simulate``; default: a 50-image 1280x960 session made
once in a temporary folder) each strategy detects the board in the same images; the
truth is the board corners projected through the true robot pose, hand-eye transform
and board pose of ``ground_truth.yaml``. Strategies:

* ``default``: OpenCV's CharucoDetector on the full image (what ``handeye solve`` does);
* ``aruco3``: the same with ``useAruco3Detection`` (markers searched on a reduced image);
* ``markers-at-1/2``, ``markers-at-1/3``: ArUco markers found on an image scaled down
  by 2 or 3, their corners scaled up, the ChArUco corners then interpolated and refined
  at full resolution (``detectBoard`` with the given markers).

A faster strategy is only worth having if it finds the same corners without a larger
error; the printout says so per strategy.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np
import yaml

from handeye_cli.core.geometry import invert_transform, transform_from_pose_rotvec
from handeye_cli.core.projection import project_camera_points
from handeye_cli.io.board_file import load_board
from handeye_cli.io.camera_file import load_camera
from handeye_cli.vision.targets.charuco import cv_charuco_board

Detect = Callable[[np.ndarray], tuple[np.ndarray | None, np.ndarray | None]]


def strategies(cv_board: cv2.aruco.CharucoBoard) -> dict[str, Detect]:
    def charuco(configure: Callable[[cv2.aruco.DetectorParameters], None] | None = None) -> Detect:
        params = cv2.aruco.DetectorParameters()
        if configure:
            configure(params)
        det = cv2.aruco.CharucoDetector(cv_board, cv2.aruco.CharucoParameters(), params)

        def run(img: np.ndarray) -> tuple[np.ndarray | None, np.ndarray | None]:
            corners, ids, _, _ = det.detectBoard(img)
            return corners, ids

        return run

    def aruco3(p: cv2.aruco.DetectorParameters) -> None:
        p.useAruco3Detection = True
        p.minMarkerLengthRatioOriginalImg = 0.02
        p.minSideLengthCanonicalImg = 16

    def reduced(scale: float) -> Detect:
        markers = cv2.aruco.ArucoDetector(cv_board.getDictionary(), cv2.aruco.DetectorParameters())
        det = cv2.aruco.CharucoDetector(cv_board)

        def run(img: np.ndarray) -> tuple[np.ndarray | None, np.ndarray | None]:
            small = cv2.resize(img, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
            mc, mi, _ = markers.detectMarkers(small)
            if mi is None:
                return None, None
            mc = tuple(((c + 0.5) / scale - 0.5).astype(np.float32) for c in mc)
            corners, ids, _, _ = det.detectBoard(img, markerCorners=mc, markerIds=mi)
            return corners, ids

        return run

    return {"default": charuco(), "aruco3": charuco(aruco3), "markers-at-1/2": reduced(0.5),
            "markers-at-1/3": reduced(1 / 3)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--session", type=Path)
    ap.add_argument("--images", type=int, default=30)
    args = ap.parse_args()
    session = args.session
    if session is None:
        session = Path(tempfile.mkdtemp(prefix="handeye-detection-")) / "session"
        handeye = str(Path(sys.executable).with_name("handeye"))
        subprocess.run([handeye, "simulate", str(session), "--poses", "50", "--image-size", "1280x960", "--seed", "7"],
                       check=True, capture_output=True)
    board = load_board(session / "board.yaml")
    camera = load_camera(session / "camera.yaml")
    truth = yaml.safe_load((session / "ground_truth.yaml").read_text())
    x, target = np.array(truth["transform"]["matrix"]), np.array(truth["target"]["matrix"])
    if truth["setup"] != "eye-in-hand":
        raise SystemExit("use an eye-in-hand session")
    names = sorted(truth["gripper2base_true"])[: args.images]
    images = {n: cv2.imread(str(session / "images" / n), cv2.IMREAD_GRAYSCALE) for n in names}
    points = board.corner_points()
    cv_board = cv_charuco_board(board)
    expected = {}
    for n in names:
        g2b = transform_from_pose_rotvec(np.array(truth["gripper2base_true"][n], dtype=float))
        t2c = invert_transform(g2b @ x) @ target
        expected[n] = project_camera_points(points @ t2c[:3, :3].T + t2c[:3, 3], camera.camera_matrix,
                                            camera.dist_coeffs)
    print(f"{len(names)} images {images[names[0]].shape[1]}x{images[names[0]].shape[0]} ({session})")
    base = None
    for name, detect in strategies(cv_board).items():
        errors, found, seconds = [], 0, []
        for n in names:
            start = time.perf_counter()
            corners, ids = detect(images[n])
            seconds.append(time.perf_counter() - start)
            if ids is None:
                continue
            ids = ids.ravel()
            found += len(ids)
            errors.append(np.linalg.norm(corners.reshape(-1, 2) - expected[n][ids], axis=1))
        err = np.concatenate(errors) if errors else np.array([np.nan])
        ms = float(np.median(seconds) * 1000)
        rms = float(np.sqrt(np.mean(err**2)))
        verdict = ""
        if base is None:
            base = (ms, found, rms)
        else:
            verdict = ("same corners, error not larger" if found >= base[1] and rms <= base[2] * 1.02
                       else "fewer corners or a larger error: not used")
        print(f"  {name:15s} {ms:6.1f} ms/image (median)  {found:5d} corners  RMS error {rms:.4f} px  "
              f"median {np.median(err):.4f} px  {verdict}")


if __name__ == "__main__":
    main()

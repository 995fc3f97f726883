"""ChArUco detection: time per image and corner error against the renderer's truth, per strategy.

    python benchmarks/detection.py [--session DIR] [--images 30] [--image-size 1280x960] [--repeat 3]

On a rendered session (``handeye simulate``; default: a 50-image 1280x960 session made
once in a temporary folder) each strategy detects the board in the same images; the
truth is the board corners projected through the true robot pose, hand-eye transform
and board pose of ``ground_truth.yaml``. Strategies:

* ``default``: OpenCV's CharucoDetector on the full image (what ``handeye solve`` does);
* ``aruco3``: the same with ``useAruco3Detection`` (markers searched on a reduced image);
* ``markers-at-1/2``, ``markers-at-1/3``: ArUco markers found on an image scaled down
  by 2 or 3, their corners scaled up, the ChArUco corners then interpolated and refined
  at full resolution (``detectBoard`` with the given markers);
* ``default-tight``: the default with ``cornerRefinementMinAccuracy`` 1e-4 and 100
  iterations (OpenCV's refinement run to convergence, its own window);
* ``default+margin-refine``: the default, then each corner refined again with
  ``cornerSubPix`` in a window clear of the markers (``CharucoFinder.refine_corners``);
* ``finder``: the board's finder as ``handeye solve`` runs it (``CharucoFinder``: markers
  by the quick search, one threshold window, on the image halved while its longer side stays
  >= 640 px, the markers it missed looked for among its rejected candidates, then the full
  image when the searches still miss markers; then the margin refinement); the printout
  counts its fallbacks to the full image.

Times are the median CPU time of the detecting thread per image over ``--repeat`` passes,
the strategies interleaved image by image, OpenCV on one thread (as ``handeye solve`` runs
each image): on a shared machine the wall time also counts the other jobs.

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
from handeye_cli.vision.targets.charuco import CharucoBoard, CharucoFinder, cv_charuco_board

Detect = Callable[[np.ndarray], tuple[np.ndarray | None, np.ndarray | None]]


def strategies(board: CharucoBoard) -> dict[str, Detect]:
    cv_board = cv_charuco_board(board)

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

    def tight(p: cv2.aruco.DetectorParameters) -> None:
        p.cornerRefinementMinAccuracy = 1e-4
        p.cornerRefinementMaxIterations = 100

    finder = CharucoFinder(board)
    plain = cv2.aruco.CharucoDetector(cv_board)

    def margin_refined(img: np.ndarray) -> tuple[np.ndarray | None, np.ndarray | None]:
        corners, ids, _, _ = plain.detectBoard(img)
        if ids is None:
            return None, None
        ids = ids.ravel().astype(np.int64)
        return finder.refine_corners(img, ids, corners.reshape(-1, 2).astype(np.float64)), ids

    def handeye(img: np.ndarray) -> tuple[np.ndarray | None, np.ndarray | None]:
        found = finder(img)
        if isinstance(found, str):
            return None, None
        return found[1], found[0]

    return {"default": charuco(), "aruco3": charuco(aruco3), "markers-at-1/2": reduced(0.5),
            "markers-at-1/3": reduced(1 / 3), "default-tight": charuco(tight),
            "default+margin-refine": margin_refined, "finder": handeye}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--session", type=Path)
    ap.add_argument("--images", type=int, default=30)
    ap.add_argument("--image-size", default="1280x960", help="of the rendered session (without --session)")
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    cv2.setNumThreads(1)
    session = args.session
    if session is None:
        session = Path(tempfile.mkdtemp(prefix="handeye-detection-")) / "session"
        handeye = str(Path(sys.executable).with_name("handeye"))
        subprocess.run([handeye, "simulate", str(session), "--poses", "50", "--image-size", args.image_size,
                        "--seed", "7"], check=True, capture_output=True)
    board = load_board(session / "board.yaml")
    camera = load_camera(session / "camera.yaml")
    truth = yaml.safe_load((session / "ground_truth.yaml").read_text())
    x, target = np.array(truth["transform"]["matrix"]), np.array(truth["target"]["matrix"])
    if truth["setup"] != "eye-in-hand":
        raise SystemExit("use an eye-in-hand session")
    names = sorted(truth["gripper2base_true"])[: args.images]
    images = {n: cv2.imread(str(session / "images" / n), cv2.IMREAD_GRAYSCALE) for n in names}
    points = board.corner_points()
    if not isinstance(board, CharucoBoard):
        raise SystemExit("use a session with a ChArUco board")
    expected = {}
    for n in names:
        g2b = transform_from_pose_rotvec(np.array(truth["gripper2base_true"][n], dtype=float))
        t2c = invert_transform(g2b @ x) @ target
        expected[n] = project_camera_points(points @ t2c[:3, :3].T + t2c[:3, 3], camera.camera_matrix,
                                            camera.dist_coeffs)
    print(f"{len(names)} images {images[names[0]].shape[1]}x{images[names[0]].shape[0]} ({session})")
    detectors = strategies(board)
    finder = CharucoFinder(board)
    fallbacks = sum(finder.quick_markers(images[n]) is None for n in names)
    seconds: dict[str, list[float]] = {name: [] for name in detectors}
    results: dict[str, dict[str, tuple[np.ndarray | None, np.ndarray | None]]] = {name: {} for name in detectors}
    for _ in range(args.repeat):
        for n in names:
            for name, detect in detectors.items():
                start = time.thread_time()
                results[name][n] = detect(images[n])
                seconds[name].append(time.thread_time() - start)
    base = None
    for name in detectors:
        errors, found = [], 0
        for n in names:
            corners, ids = results[name][n]
            if ids is None or corners is None:
                continue
            ids = ids.ravel()
            found += len(ids)
            errors.append(np.linalg.norm(corners.reshape(-1, 2) - expected[n][ids], axis=1))
        err = np.concatenate(errors) if errors else np.array([np.nan])
        ms = float(np.median(seconds[name]) * 1000)
        rms = float(np.sqrt(np.mean(err**2)))
        verdict = ""
        if base is None:
            base = (ms, found, rms)
        else:
            verdict = ("same corners, error not larger" if found >= base[1] and rms <= base[2]
                       else "fewer corners or a larger error")
            verdict += f", {base[0] / ms:.2f}x the default's speed"
        if name == "finder":
            verdict += f"; full-image search on {fallbacks} of {len(names)} images"
        print(f"  {name:22s} {ms:6.1f} ms/image (median CPU)  {found:5d} corners  RMS error {rms:.4f} px  "
              f"median {np.median(err):.4f} px  max {np.max(err):.3f} px  {verdict}")


if __name__ == "__main__":
    main()

"""Held-out reprojection RMS of an intrinsic calibration under three stopping criteria.

    python benchmarks/intrinsics_criteria.py [SESSION ...]   (default: calib_data and ../shared/data/*)

For each session the board is detected in every image (the images in the order solve
takes them), and the images are split into halves: by even and odd index, then 10
seeded random halves. The camera is calibrated on one half (5-coefficient model) with
each criteria, and on every image of the other half the board pose is fitted with those
intrinsics (``solvePnP``, then ``solvePnPRefineLM``); the held-out RMS pools the
reprojection error of every corner, both directions of every split.

The criteria: OpenCV's default (none given), OpenCV 4's documented default (30
iterations, machine epsilon) and :data:`handeye_cli.vision.intrinsics.CALIBRATION_CRITERIA`.
"""

from __future__ import annotations

import sys
from pathlib import Path

import cv2
import numpy as np

from handeye_cli.io.board_file import load_board
from handeye_cli.io.session import list_images
from handeye_cli.vision.detect import detect_images
from handeye_cli.vision.intrinsics import CALIBRATION_CRITERIA
from handeye_cli.vision.targets.base import MIN_CORNERS_FOR_POSE

ROOT = Path(__file__).resolve().parents[1]
CRITERIA = {
    f"OpenCV {cv2.__version__} default": None,
    "30 iterations, machine epsilon": (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 30, float(np.finfo(float).eps)),
    f"handeye {CALIBRATION_CRITERIA[1:]}": CALIBRATION_CRITERIA,
}


def held_out_squares(train, test, size, criteria) -> tuple[float, int, float]:
    """(sum of squared held-out errors px^2, corners, in-sample RMS px) of one direction of one split."""
    obj = [d.object_points.astype(np.float32).reshape(-1, 1, 3) for d in train]
    img = [d.image_points.astype(np.float32).reshape(-1, 1, 2) for d in train]
    extra = {} if criteria is None else {"criteria": criteria}
    rms, k, dist, *_ = cv2.calibrateCamera(obj, img, size, None, None, flags=0, **extra)
    squares, corners = 0.0, 0
    for d in test:
        o, i = d.object_points.astype(np.float64), d.image_points.astype(np.float64)
        _, r, t = cv2.solvePnP(o, i, k, dist)
        r, t = cv2.solvePnPRefineLM(o, i, k, dist, r, t)
        projected, _ = cv2.projectPoints(o, r, t, k, dist)
        squares += float(np.sum((projected.reshape(-1, 2) - i) ** 2))
        corners += len(o)
    return squares, corners, float(rms)


def main(sessions: list[Path]) -> None:
    for root in sessions:
        board = load_board(root / "board.yaml")
        outcomes = detect_images(list_images(root / "images"), board, jobs=2)
        dets = [o.detection for o in outcomes if o.detection is not None]
        dets = [d for d in dets if len(d.corner_ids) >= MIN_CORNERS_FOR_POSE]
        rng = np.random.default_rng(0)
        splits = [np.arange(len(dets)) % 2 == 0] + [rng.permutation(len(dets)) < len(dets) // 2 for _ in range(10)]
        print(f"{root.name}: {len(dets)} images, {len(splits)} splits into halves, both directions")
        for name, criteria in CRITERIA.items():
            squares, corners, fits = 0.0, 0, []
            for mask in splits:
                halves = [d for d, m in zip(dets, mask) if m], [d for d, m in zip(dets, mask) if not m]
                for a, b in ((0, 1), (1, 0)):
                    s, n, rms = held_out_squares(halves[a], halves[b], dets[0].image_size, criteria)
                    squares, corners = squares + s, corners + n
                    fits.append(rms)
            print(f"  {name:40s} held-out RMS {np.sqrt(squares / corners):.6f} px, "
                  f"mean in-sample {np.mean(fits):.6f} px")


if __name__ == "__main__":
    given = [Path(a) for a in sys.argv[1:]]
    shared = sorted(p for p in (ROOT.parent / "shared" / "data").glob("*") if (p / "board.yaml").is_file())
    main(given or [ROOT / "calib_data", *shared])

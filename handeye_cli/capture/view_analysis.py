"""The live view's work threads: the preview (newest frame with the board drawn) and the analysis
(thumbnails, coverage, spread, the solve of the samples so far). See :mod:`handeye_cli.capture.view`.
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from handeye_cli.capture.camera import CameraError, CameraSource
from handeye_cli.capture.view_state import (
    MAX_COVERAGE_POINTS,
    PREDICT_INTERVAL_S,
    PREVIEW_JPEG_QUALITY,
    PREVIEW_MAX_FPS,
    PREVIEW_MAX_WIDTH,
    THUMB_WIDTH,
    PreviewFrame,
    ViewState,
)
from handeye_cli.core.board import Board
from handeye_cli.core.coverage import board_fill, format_spread, next_pose_hint, pose_spread, spread_targets
from handeye_cli.core.errors import HandEyeError
from handeye_cli.core.geometry import transform_from_pose_rotvec
from handeye_cli.core.model import Detection, DetectionOutcome
from handeye_cli.core.records import record
from handeye_cli.io.session_writer import Sample
from handeye_cli.vision.detect import BoardDetector, detect_images
from handeye_cli.vision.intrinsics import COVERAGE_GRID, coverage_grid
from handeye_cli.vision.overlays import DETECTED_BGR, draw_detection

Image = NDArray[np.uint8]


def run_preview(state: ViewState, camera: CameraSource, board: Board, stop: threading.Event) -> None:
    detector = BoardDetector(board)
    last_monotonic = 0.0
    while not stop.is_set():
        if not state.watched():
            state.viewer_arrived.clear()
            state.viewer_arrived.wait(0.5)
            continue
        started = time.monotonic()
        try:
            frame = camera.fresh_frame(after=last_monotonic, frames=1, timeout_s=1.0)
        except CameraError:
            stop.wait(0.5)  # the capture loop reports the camera's failure
            continue
        last_monotonic = frame.monotonic
        try:
            jpeg, corners = render_preview(frame.image, detector, board)
        except Exception as err:  # noqa: BLE001 - the view must never stop the capture: skip the frame
            state.put_log(f"live view: cannot draw frame {frame.number} ({type(err).__name__}: {err})")
            stop.wait(1.0)
            continue
        state.put_frame(PreviewFrame(jpeg, frame.number, frame.host_time, corners))
        stop.wait(max(0.0, started + 1.0 / PREVIEW_MAX_FPS - time.monotonic()))


def render_preview(image: Image, detector: BoardDetector, board: Board,
                   max_width: int = PREVIEW_MAX_WIDTH) -> tuple[bytes, int | None]:
    """A camera frame shrunk to ``max_width``, with the board's corners and axes drawn, as JPEG.

    Parameters
    ----------
    image : (H, W, 3) BGR or (H, W) grey, uint8.
    detector : a detector of ``board`` (used from this thread only).

    Returns
    -------
    (JPEG bytes, corners found or None when the board is not in view)
    """
    bgr = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR) if image.ndim == 2 else image
    height, width = bgr.shape[:2]
    if width > max_width:
        bgr = cv2.resize(bgr, (max_width, int(round(height * max_width / width))), interpolation=cv2.INTER_AREA)
    else:
        bgr = bgr.copy()
    gray = cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY)
    outcome = detector.detect(gray, "live")
    corners = None
    if outcome.detection is not None:
        corners = len(outcome.detection.corner_ids)
        draw_detection(bgr, outcome.detection, board)
    ok, buf = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, PREVIEW_JPEG_QUALITY])
    if not ok:  # pragma: no cover - JPEG encoding of a uint8 image does not fail
        raise cv2.error("cannot encode the preview as JPEG")
    return buf.tobytes(), corners


@record
class _SampleView:
    """What the page shows of one sample; ``detection`` feeds the coverage map and the solve."""

    thumb: bytes | None
    detection: Detection | None
    fill: float | None
    reason: str | None = None  # why there is no detection (a resumed image the board is not found in)


class Analysis:
    """The analysis thread: takes the loop's sample lists, publishes what the page shows of them."""

    def __init__(self, state: ViewState, board: Board, root: Path, setup: str, stop: threading.Event) -> None:
        self.state, self.board, self.root, self.setup, self.stop = state, board, root, setup, stop
        self._cond = threading.Condition()
        self._samples: tuple[Sample, ...] = ()
        self._new: deque[tuple[str, Image, Detection]] = deque()
        self._revision = 0  # counts submits: an undo and a new sample of the same name differ
        self._views: dict[str, _SampleView] = {}
        self._published = 0
        self._predicted = 0
        self._predicted_at = -math.inf

    def submit(self, samples: tuple[Sample, ...], new: tuple[str, Image, Detection] | None) -> None:
        """From the loop: the samples now, and the image of the one just taken (never waits long)."""
        with self._cond:
            self._samples = samples
            if new is not None:
                self._new.append(new)
            self._revision += 1
            self._cond.notify()

    def run(self) -> None:
        while not self.stop.is_set():
            with self._cond:
                self._cond.wait_for(lambda: self._revision != self._published or self.stop.is_set(),
                                    timeout=PREDICT_INTERVAL_S / 2)
                revision, samples, new = self._revision, self._samples, list(self._new)
                self._new.clear()
            try:
                if revision != self._published:
                    for name, image, detection in new:
                        self._views[name] = _SampleView(_thumbnail(image, detection), detection,
                                                        board_fill(detection.image_points, detection.image_size))
                    names = {s.image for s in samples}
                    self._views = {k: v for k, v in self._views.items() if k in names}  # undone ones go
                    self._describe_resumed(samples)
                    self._publish_session(samples)
                    self._published = revision
                if revision != self._predicted and time.monotonic() - self._predicted_at >= PREDICT_INTERVAL_S:
                    self._predicted, self._predicted_at = revision, time.monotonic()
                    self.state.put_prediction(self._predict(samples))
            except Exception as err:  # noqa: BLE001 - the view must never stop the capture
                self.state.put_log(f"live view: analysis failed ({type(err).__name__}: {err})")

    def _describe_resumed(self, samples: tuple[Sample, ...]) -> None:
        """Samples of earlier runs (no detection in memory): detect their images once."""
        todo = [s.image for s in samples if s.image not in self._views]
        if not todo:
            return
        paths = [self.root / "images" / name for name in todo]
        for name, path, outcome in zip(todo, paths, detect_images(paths, self.board, jobs=1)):
            image = cv2.imread(str(path), cv2.IMREAD_COLOR)
            detection = outcome.detection
            self._views[name] = _SampleView(
                None if image is None else _thumbnail(image, detection), detection,
                None if detection is None else board_fill(detection.image_points, detection.image_size),
                outcome.reason)

    def _publish_session(self, samples: tuple[Sample, ...]) -> None:
        views = [self._views.get(s.image) for s in samples]
        rows = []
        for sample, view in zip(samples, views):
            rows.append({"image": sample.image, "run": sample.run, "corners": sample.corners,
                         "fill": None if view is None or view.fill is None else round(view.fill, 4),
                         "thumb": view is not None and view.thumb is not None})
        detections = [v.detection for v in views if v is not None and v.detection is not None]
        spread = pose_spread(transform_from_pose_rotvec(np.array([s.tcp_pose for s in samples]).reshape(-1, 6)),
                             [s.view for s in samples])
        session = {
            "samples": rows,
            "coverage": _coverage_json(detections),
            "spread": {"text": format_spread(spread), "hint": next_pose_hint(spread),
                       "targets": [{"name": t.name, "value": None if t.value is None else round(t.value, 3),
                                    "target": t.target, "unit": t.unit, "met": t.met}
                                   for t in spread_targets(spread)]},
        }
        thumbs = {s.image: v.thumb for s, v in zip(samples, views) if v is not None and v.thumb is not None}
        self.state.put_session(session, thumbs)

    def _predict(self, samples: tuple[Sample, ...]) -> dict[str, Any]:
        """Solve the samples so far as ``handeye solve`` would; the refinement's 1-sigma."""
        from handeye_cli.io.camera_file import load_camera
        from handeye_cli.io.poses import RobotPoses
        from handeye_cli.pipeline.observe import DetectionPass, gather_observations
        from handeye_cli.pipeline.solve import MIN_POSES, solve_observations

        n = len(samples)
        if n < MIN_POSES:
            return {"status": "waiting", "samples": n, "message": f"{n} of the {MIN_POSES} samples a solve needs"}
        started = time.monotonic()
        camera_file = self.root / "camera.yaml"
        try:
            camera = load_camera(camera_file) if camera_file.is_file() else None
            tcp = np.array([s.tcp_pose for s in samples])
            poses = RobotPoses(transform_from_pose_rotvec(tcp), [s.image for s in samples], "the capture",
                               list(range(2, n + 2)), tcp)
            known = {s.image: DetectionOutcome(s.image, v.detection, v.reason)
                     for s in samples if (v := self._views.get(s.image)) is not None}
            obs = gather_observations(self.root / "images", poses, self.board, camera, self.setup,
                                      DetectionPass(jobs=1, detected=known))
            result = solve_observations(obs)
        except HandEyeError as err:
            return {"status": "not yet", "samples": n, "message": str(err)}
        seconds = time.monotonic() - started
        intrinsics = ("camera.yaml" if camera is not None
                      else f"calibrated from these {len(obs.images)} images (no camera.yaml)")
        out: dict[str, Any] = {
            "status": "ok", "samples": n, "transform": result.transform_name, "images_used": len(result.images_used),
            "outliers": len(result.outliers), "intrinsics": intrinsics, "seconds": round(seconds, 3),
            "warnings": list(result.warnings)[:3],
        }
        if result.transform_sigma is None:
            out.update(status="no covariance", message="the refinement did not run or did not lower the cost")
            return out
        sigma = np.asarray(result.transform_sigma, dtype=float)
        out.update(translation_mm=[round(v, 4) for v in (sigma[:3] * 1000.0).tolist()],
                   rotation_deg=[round(v, 5) for v in np.degrees(sigma[3:]).tolist()],
                   translation_norm_mm=round(float(np.linalg.norm(sigma[:3]) * 1000.0), 4),
                   rotation_norm_deg=round(float(np.degrees(np.linalg.norm(sigma[3:]))), 5))
        return out


def _thumbnail(image: Image, detection: Detection | None) -> bytes | None:
    bgr = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR) if image.ndim == 2 else image
    height, width = bgr.shape[:2]
    scale = THUMB_WIDTH / width
    small = cv2.resize(bgr, (THUMB_WIDTH, max(1, int(round(height * scale)))), interpolation=cv2.INTER_AREA)
    if detection is not None:
        for x, y in detection.image_points * scale:
            cv2.circle(small, (int(round(x * 16)), int(round(y * 16))), 2 * 16, DETECTED_BGR, 1, cv2.LINE_AA, 4)
    ok, buf = cv2.imencode(".jpg", small, [cv2.IMWRITE_JPEG_QUALITY, 80])
    return buf.tobytes() if ok else None


def _coverage_json(detections: list[Detection]) -> dict[str, Any] | None:
    """Where the corners landed: points (thinned), the grid cells hit, the fraction covered."""
    if not detections:
        return None
    size = detections[0].image_size
    covered = coverage_grid(detections, size, COVERAGE_GRID)
    points = np.concatenate([d.image_points for d in detections])
    step = max(1, math.ceil(len(points) / MAX_COVERAGE_POINTS))
    return {"image_size": list(size), "grid": list(COVERAGE_GRID), "covered": covered.astype(int).tolist(),
            "fraction": round(float(covered.mean()), 4), "corners": int(len(points)),
            "points": np.round(points[::step], 1).tolist()}

"""``handeye plan``: choose the capture's robot stations before moving, and predict their accuracy.

:func:`plan_capture` reads the board and camera files, completes the chain at the start
pose (:func:`resolve_plan_setup`: two of the rough answer, the board pose and an image
taken at the start pose give the third), draws candidate stations that meet the
constraints, picks the ones that minimise the predicted error (:mod:`handeye_cli.core.plan`),
and writes ``plan.yaml``, the URScript program and the preview images through their
owners in ``io/`` (:mod:`handeye_cli.io.plan_file`) and :mod:`handeye_cli.vision.render`.

:func:`simulate_observations` makes what a set of stations would give, with noise (corners
projected exactly, no rendering), for checking the prediction against the real solve
(tests/pipeline/test_plan.py, benchmarks/plan.py).
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field, replace
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

from handeye_cli.core import plan as core_plan
from handeye_cli.core.board import Board
from handeye_cli.core.camera import CameraIntrinsics
from handeye_cli.core.errors import DataError, DetectionError, UsageError
from handeye_cli.core.geometry import invert_transform, transform_from_pose_rotvec
from handeye_cli.core.model import SETUPS, Detection, Observations
from handeye_cli.core.plan import Plan, PlanConstraints, PlanNoise, PlanSetup
from handeye_cli.core.projection import project_camera_points
from handeye_cli.io.atomic import atomic_write_bytes, refuse_overwriting_inputs
from handeye_cli.io.board_file import load_board
from handeye_cli.io.camera_file import load_camera
from handeye_cli.io.plan_file import DEFAULT_DWELL_S, MOVES, write_plan, write_urscript
from handeye_cli.pipeline.simulate import PRINT_MARGIN_M, ImageQuality, perturb
from handeye_cli.pipeline.solve import MIN_POSES
from handeye_cli.vision.detect import detect_images, estimate_target2cam
from handeye_cli.vision.render import render_view
from handeye_cli.vision.targets import board_texture

Array = NDArray[np.float64]

#: Most stations a plan makes.
MAX_STATIONS = 200
#: The options that give the rough answer and the board pose, per setup.
TRANSFORM_OPTIONS = {"eye-in-hand": "--cam2gripper", "eye-to-hand": "--cam2base"}
TARGET_OPTIONS = {"eye-in-hand": "--target2base", "eye-to-hand": "--target2gripper"}
#: What to relax when a constraint leaves too few stations: the option and its value now.
_RELAX = {
    "in_view": ("the board wholly in view", "--distance-m (further away) or --max-tilt-deg"),
    "distance": ("the camera-board distance", "--distance-m"),
    "tilt": ("the tilt against the board normal", "--max-tilt-deg"),
    "fill": ("the board's fill of the image", "--min-fill"),
    "travel": ("the travel from the start", "--max-travel-mm"),
    "rotation": ("the rotation from the start", "--max-rotation-deg"),
    "workspace": ("the workspace box", "--workspace-m"),
    "min_motion": ("the minimum motion from the start", "--max-travel-mm or --max-rotation-deg"),
}


@dataclass(frozen=True)
class PlanRequest:
    """What ``handeye plan`` was asked.

    Attributes
    ----------
    setup : ``"eye-in-hand"`` or ``"eye-to-hand"``.
    start_tcp_pose : (6,) the TCP pose at the start (gripper2base: metres, rotation vector radians).
    board_file, camera_file : the board and the camera (the camera file must give the image size).
    stations : how many stations to plan.
    cam2hand_pose : (6,) the rough answer (``cam2gripper`` or ``cam2base``), or None.
    target2world_pose : (6,) the board pose (``target2base`` or ``target2gripper``), or None.
    image : an image taken at the start pose, or None. Exactly two of the three are given.
    distance_m : (min, max) camera-board distance, or None for one from the camera and board.
    max_tilt_deg, min_fill, max_travel_mm, max_rotation_deg, workspace_m : the other constraints
        (see :class:`handeye_cli.core.plan.PlanConstraints`).
    noise : the noise the prediction assumes.
    lever_m : the score's lever arm, or None for the camera-board distance at the start.
    seed : seed of the candidate draw (the same seed, the same plan).
    out : where to write plan.yaml.
    urscript : where to write the URScript program, or None; ``move``, ``dwell_s`` its moves.
    preview_dir : where to render each station's view (``<k>.png``), or None.
    station_chain : the robot's own check of the chosen stations as it would move through
        them, ``gripper2base`` (N, 4, 4) -> :class:`StationChain` (``handeye plan
        --check-on-robot``: the order of the moves, then the controller's safety limits,
        inverse kinematics and joint moves of each from the one before, as ``handeye
        capture-plan`` checks them); the plan takes that order, and refused stations are replaced.
    """

    setup: str
    start_tcp_pose: Array
    board_file: Path
    camera_file: Path
    stations: int = core_plan.DEFAULT_STATIONS
    cam2hand_pose: Array | None = None
    target2world_pose: Array | None = None
    image: Path | None = None
    distance_m: tuple[float, float] | None = None
    max_tilt_deg: float = core_plan.DEFAULT_MAX_TILT_DEG
    min_fill: float = core_plan.DEFAULT_MIN_FILL
    max_travel_mm: float = core_plan.DEFAULT_MAX_TRAVEL_M * 1000.0
    max_rotation_deg: float = core_plan.DEFAULT_MAX_ROTATION_DEG
    workspace_m: tuple[float, float, float, float, float, float] | None = None
    noise: PlanNoise = field(default_factory=PlanNoise)
    lever_m: float | None = None
    seed: int = 0
    out: Path = Path("plan.yaml")
    urscript: Path | None = None
    move: str = "movel"
    dwell_s: float = DEFAULT_DWELL_S
    preview_dir: Path | None = None
    station_chain: Callable[[Array], StationChain] | None = None


@dataclass(frozen=True)
class StationChain:
    """A robot's verdict on a plan's stations as it would move through them.

    Attributes
    ----------
    order : (N,) the order to move through them: indices into the stations it was given.
    refused : (N,) per station in that order, the kind of refusal (``"a configuration
        flip"``, ``"out of reach"``, ...), or None when it passed.
    """

    order: list[int]
    refused: list[str | None]


#: Rounds of plan -> check on the robot -> replace the refused stations, at the most.
MAX_CHECK_ROUNDS = 12


@dataclass
class PlanOutcome:
    """What :func:`plan_capture` made: the plan and the files written."""

    plan: Plan
    written: list[Path]
    notes: list[str]


def check_request(request: PlanRequest) -> None:
    """Refuse a request that cannot be planned, naming the option (:class:`UsageError`, exit 2)."""
    r = request
    if r.setup not in SETUPS:
        raise UsageError(f"--setup must be eye-in-hand or eye-to-hand, got {r.setup!r}")
    if not MIN_POSES <= r.stations <= MAX_STATIONS:
        raise UsageError(f"--stations must be from {MIN_POSES} to {MAX_STATIONS}, got {r.stations}")
    if r.distance_m is not None and not 0 < r.distance_m[0] < r.distance_m[1]:
        raise UsageError(f"--distance-m must be MIN,MAX with 0 < MIN < MAX metres, got {r.distance_m}")
    if r.workspace_m is not None:
        box = np.asarray(r.workspace_m, dtype=float)
        if not np.all(box[:3] < box[3:]):
            raise UsageError(f"--workspace-m must be XMIN,YMIN,ZMIN,XMAX,YMAX,ZMAX with each MIN < MAX, got "
                             f"{','.join(f'{v:g}' for v in box)}")
        start = np.asarray(r.start_tcp_pose, dtype=float)[:3]
        if np.any(start < box[:3]) or np.any(start > box[3:]):
            raise UsageError("the start pose's position is outside --workspace-m: check the box (base frame, metres)")
    given = [r.cam2hand_pose is not None, r.target2world_pose is not None, r.image is not None]
    if sum(given) != 2:
        x_opt, t_opt = TRANSFORM_OPTIONS[r.setup], TARGET_OPTIONS[r.setup]
        raise UsageError(
            f"{r.setup}: give two of {x_opt} (the rough answer), {t_opt} (the board pose) and --image (taken at "
            f"the start pose): the third follows from them ({sum(given)} given)"
        )
    if r.move not in MOVES:
        raise UsageError(f"--urscript-move must be one of {', '.join(MOVES)}, got {r.move!r}")
    if r.lever_m is not None and not r.lever_m > 0:
        raise UsageError(f"--lever-m must be a positive number of metres, got {r.lever_m}")


def board_pose_from_image(image: Path, board: Board, camera: CameraIntrinsics) -> Array:
    """``target2cam`` (4, 4) from one image of the board.

    Raises
    ------
    DetectionError
        The board is not found, or too few of its corners.
    DataError
        The image's size is not the camera file's.
    """
    outcome = detect_images([image], board, jobs=1)[0]
    if outcome.detection is None:
        raise DetectionError(f"{image}: {outcome.reason or 'board not found'}: take an image with the board in view")
    det = outcome.detection
    if camera.image_size is not None and tuple(det.image_size) != tuple(camera.image_size):
        raise DataError(f"{image} is {det.image_size[0]}x{det.image_size[1]} pixels, the camera file's images are "
                        f"{camera.image_size[0]}x{camera.image_size[1]}: use an image of that camera at that size")
    if len(det.corner_ids) < core_plan.MIN_CORNERS:
        raise DetectionError(f"{image}: only {len(det.corner_ids)} board corners found: take an image with the "
                             "whole board in view")
    target2cam, _ = estimate_target2cam(det, camera)
    return target2cam


def resolve_plan_setup(request: PlanRequest, board: Board, camera: CameraIntrinsics) -> PlanSetup:
    """The cell at the start pose: the chain ``hand2world @ X @ target2cam = T`` completed.

    Two of the rough answer X, the board pose T and an image at the start (its
    ``target2cam``) give the third.

    Raises
    ------
    DataError
        The board would be behind the camera, or facing away from it, at the start pose.
    """
    r = request
    gripper2base = transform_from_pose_rotvec(np.asarray(r.start_tcp_pose, dtype=float))
    hand2world = gripper2base if r.setup == "eye-in-hand" else invert_transform(gripper2base)
    x = None if r.cam2hand_pose is None else transform_from_pose_rotvec(np.asarray(r.cam2hand_pose, dtype=float))
    t = None if r.target2world_pose is None else transform_from_pose_rotvec(
        np.asarray(r.target2world_pose, dtype=float))
    x_opt, t_opt = TRANSFORM_OPTIONS[r.setup], TARGET_OPTIONS[r.setup]
    if sum(v is not None for v in (x, t, r.image)) != 2:
        raise UsageError(f"{r.setup}: give two of {x_opt}, {t_opt} and --image")
    if r.image is not None:
        target2cam = board_pose_from_image(r.image, board, camera)
        if x is not None:
            t = hand2world @ x @ target2cam
        elif t is not None:
            x = invert_transform(hand2world) @ t @ invert_transform(target2cam)
    if x is None or t is None:  # pragma: no cover - two of three, checked above
        raise UsageError(f"{r.setup}: give two of {x_opt}, {t_opt} and --image")
    ps = PlanSetup(r.setup, gripper2base, x, t, board, camera)
    start = ps.target2cam_start
    centre = start[:3, :3] @ ps.board_centre + start[:3, 3]
    if centre[2] <= 0 or start[:3, 2] @ centre <= 0:
        where = "behind the camera" if centre[2] <= 0 else "facing away from the camera"
        raise DataError(
            f"at the start pose the board would be {where} ({centre[2] * 1000:.0f} mm along the optical axis): check "
            f"--start-pose, {x_opt} and {t_opt} (directions and units: docs/conventions.md)"
        )
    return ps


def _too_few_message(candidates: core_plan.Candidates, wanted: int, constraints: PlanConstraints) -> str:
    name = candidates.most_limiting()
    what, option = _RELAX[name]
    lo, hi = constraints.distance_m
    now = {
        "distance": f"{lo:.2f}-{hi:.2f} m",
        "tilt": f"{math.degrees(constraints.max_tilt_rad):g} deg",
        "fill": f"{constraints.min_fill:g}",
        "travel": f"{constraints.max_travel_m * 1000:g} mm",
        "rotation": f"{math.degrees(constraints.max_rotation_rad):g} deg",
    }.get(name)
    limit = f" ({now})" if now else ""
    return (
        f"only {len(candidates)} of {candidates.tried} stations tried meet every constraint, {wanted} are needed: "
        f"{what}{limit} rules out {candidates.violated[name]} ({candidates.only_violated[name]} by itself): "
        f"relax {option}"
    )


def render_preview(plan: Plan, folder: Path, quality: ImageQuality | None = None, jobs: int | None = None
                   ) -> list[Path]:
    """Render what the camera sees at each station into ``folder/<k>.png`` (k = 1, ..., N).

    The simulator's renderer (:func:`handeye_cli.vision.render.render_view`) with the
    board printed on paper with a :data:`handeye_cli.pipeline.simulate.PRINT_MARGIN_M` border.
    """
    ps = plan.plan_setup
    quality = quality or ImageQuality()
    if os.path.lexists(folder) and not folder.is_dir():
        raise UsageError(f"--preview {folder} is a file, not a folder")
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise UsageError(f"cannot create --preview folder {folder}: {err.strerror or err}") from err
    texture = board_texture(ps.board, px_per_square=120)
    size = ps.image_size

    def one(k: int) -> Path:
        img = render_view(
            texture, ps.board.size_m, plan.target2cam[k], ps.camera.camera_matrix, ps.camera.dist_coeffs, size,
            np.random.default_rng(k), margin_m=PRINT_MARGIN_M, blur_sigma_px=quality.blur_px,
            noise_sigma=quality.sensor_noise,
        )
        ok, buf = cv2.imencode(".png", img)
        if not ok:  # pragma: no cover
            raise DataError(f"cannot encode the preview of station {k + 1}")
        path = folder / f"{k + 1}.png"
        atomic_write_bytes(path, buf.tobytes())
        return path

    n = len(plan.target2cam)
    with ThreadPoolExecutor(max(1, min(jobs or os.cpu_count() or 1, n))) as pool:
        return list(pool.map(one, range(n)))


def _plan_stations(ps: PlanSetup, constraints: PlanConstraints, r: PlanRequest,
                   candidates: core_plan.Candidates) -> Plan:
    try:
        return core_plan.plan_stations(ps, constraints, r.noise, candidates, r.stations, r.lever_m)
    except ValueError as err:
        raise UsageError(f"{err}: relax --max-travel-mm or --max-rotation-deg, or plan fewer --stations") from err


def _plan_checked(ps: PlanSetup, constraints: PlanConstraints, r: PlanRequest, candidates: core_plan.Candidates,
                  chain_check: Callable[[Array], StationChain], notes: list[str]) -> Plan:
    """Plan; let the robot order the chosen stations and check them as the chain it would move
    through; put them in that order (the prediction recomputed for it); drop the refused ones
    from the pool and plan again, until a chain passes."""
    refused: dict[str, int] = {}
    dropped: set[bytes] = set()
    checked: set[bytes] = set()
    pool = candidates
    for _ in range(MAX_CHECK_ROUNDS):
        plan = _plan_stations(ps, constraints, r, pool)
        chain = chain_check(plan.gripper2base)
        ordered = core_plan.plan_in_order(plan, chain.order)
        checked.update(g2b.tobytes() for g2b in ordered.gripper2base)
        for g2b, why in zip(ordered.gripper2base, chain.refused, strict=True):
            if why is not None:
                dropped.add(g2b.tobytes())
                refused[why] = refused.get(why, 0) + 1
        if all(why is None for why in chain.refused):
            if refused:
                reasons = "; ".join(f"{n} {why}" for why, n in sorted(refused.items(), key=lambda kv: -kv[1]))
                notes.append(f"the robot refused {sum(refused.values())} of the {len(checked)} stations it checked "
                             f"({reasons}): replaced by others")
            else:
                notes.append(f"the robot accepted every one of the {len(checked)} stations it checked")
            notes.append("stations in the order the arm moves through them (nearest neighbour in joint space from "
                         "the start), each checked from the one before, as capture-plan checks them; the predicted "
                         "1-sigma after k stations is for that order")
            return ordered
        keep = np.array([g2b.tobytes() not in dropped for g2b in pool.gripper2base])
        if keep.sum() < r.stations:
            break
        pool = pool.subset(keep)
    raise UsageError(
        f"the robot refused {sum(refused.values())} of the {len(checked)} stations it checked and too few are left: "
        "relax --max-travel-mm or --max-rotation-deg, plan fewer --stations, or start from a pose nearer the middle "
        "of the arm's reach"
    )


def plan_capture(request: PlanRequest) -> PlanOutcome:
    """Plan the stations, write ``plan.yaml`` (and the URScript program and previews if asked).

    Raises
    ------
    UsageError
        A bad option; an output that is an input; too few stations meet the constraints
        (the message names the constraint to relax).
    DataError
        Unreadable board or camera file, a camera file without the image size, an image
        without the board, a start pose at which the board cannot be seen.
    """
    r = request
    check_request(r)
    refuse_overwriting_inputs([("--out", r.out), ("--urscript", r.urscript)], [r.board_file, r.camera_file, r.image])
    board = load_board(r.board_file)
    camera = load_camera(r.camera_file)
    if camera.image_size is None:
        raise DataError(f"{r.camera_file} does not give the image size: add image_width and image_height")
    ps = resolve_plan_setup(r, board, camera)
    border = PRINT_MARGIN_M
    notes: list[str] = []
    if r.distance_m is None:
        try:
            distance = core_plan.default_distance_range(board, camera, r.min_fill, core_plan.DEFAULT_MARGIN_PX, border)
        except ValueError as err:
            raise UsageError(f"{err}: lower --min-fill or give --distance-m") from err
        notes.append(f"camera-board distance {distance[0]:.2f}-{distance[1]:.2f} m: from the board's size and the "
                     f"field of view (the board just fits; it fills {r.min_fill:.0%})")
    else:
        distance = (float(r.distance_m[0]), float(r.distance_m[1]))
    constraints = PlanConstraints(
        distance_m=distance,
        max_tilt_rad=math.radians(r.max_tilt_deg),
        min_fill=r.min_fill,
        max_travel_m=r.max_travel_mm / 1000.0,
        max_rotation_rad=math.radians(r.max_rotation_deg),
        workspace_m=r.workspace_m,
        border_m=border,
    )
    start_view = core_plan.station_figures(ps, constraints, ps.target2cam_start[None])
    if not start_view.in_view[0]:
        notes.append("the board is not wholly in view at the start pose (as the plan assumes it): check the "
                     "start pose and the board pose")
    candidates = core_plan.generate_candidates(ps, constraints, np.random.default_rng(r.seed))
    if len(candidates) < r.stations:
        raise UsageError(_too_few_message(candidates, r.stations, constraints))
    if r.station_chain is None:
        plan = _plan_stations(ps, constraints, r, candidates)
    else:
        plan = _plan_checked(ps, constraints, r, candidates, r.station_chain, notes)
    sources = {"board_file": str(r.board_file), "camera_file": str(r.camera_file)}
    if r.image is not None:
        sources["image_file"] = str(r.image)
    written = [r.out]
    write_plan(r.out, plan, sources)
    if r.urscript is not None:
        write_urscript(r.urscript, plan, r.move, r.dwell_s, source=str(r.out))
        written.append(r.urscript)
    if r.preview_dir is not None:
        written += render_preview(plan, r.preview_dir)
    return PlanOutcome(plan, written, notes)


def simulate_observations(
    plan_setup: PlanSetup,
    gripper2base: Array,
    noise: PlanNoise,
    rng: np.random.Generator,
    margin_px: float = 0.0,
) -> Observations:
    """What the stations would give with noise: corners projected exactly plus noise, reported poses perturbed.

    The cell is ``plan_setup`` taken as the truth (its ``cam2hand`` and ``target2world``).
    Each station's true TCP pose is ``gripper2base[i]``; the reported one is perturbed in
    the TCP frame by ``noise.robot_sigma_m`` / ``robot_sigma_rad`` per axis, as
    :func:`handeye_cli.pipeline.simulate.perturb` does; the corners get
    ``noise.pixel_sigma`` per coordinate. Corners outside the image (by ``margin_px``) or
    behind the camera are not seen; stations with fewer than
    :data:`handeye_cli.core.plan.MIN_CORNERS` are left out (listed in ``skipped``).
    Board poses come from PnP (:func:`handeye_cli.vision.detect.estimate_target2cam`).
    """
    ps = plan_setup
    cam = ps.camera
    w, h = ps.image_size
    pts = ps.board.corner_points()
    ids = np.arange(len(pts))
    truth = np.asarray(gripper2base, dtype=float)
    dets, reported, skipped = [], [], {}
    for k, g2b in enumerate(truth):
        name = f"{k + 1:03d}.png"
        t2c = ps.target2cam(g2b)
        pc = pts @ t2c[:3, :3].T + t2c[:3, 3]
        front = pc[:, 2] > 0.05
        uv = np.full((len(pts), 2), -1e9)
        if np.any(front):
            uv[front] = project_camera_points(pc[front], cam.camera_matrix, cam.dist_coeffs)
        uv = uv + rng.normal(scale=noise.pixel_sigma, size=uv.shape)
        seen = front & np.all((uv >= margin_px) & (uv <= np.array([w - 1, h - 1]) - margin_px), axis=1)
        noisy_pose = perturb(g2b, rng, noise.robot_sigma_m, noise.robot_sigma_rad)
        if seen.sum() < core_plan.MIN_CORNERS:
            skipped[name] = f"only {int(seen.sum())} board corners in view"
            continue
        dets.append(Detection(name, (w, h), ids[seen], uv[seen], pts[seen]))
        reported.append(noisy_pose)
    poses = [estimate_target2cam(d, cam) for d in dets]
    return Observations(
        ps.setup,
        [d.image for d in dets],
        dets,
        np.array(reported).reshape(-1, 4, 4),
        np.array([p for p, _ in poses]).reshape(-1, 4, 4),
        [rms for _, rms in poses],
        replace(cam, source="file"),
        skipped,
    )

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
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

from handeye_cli.core import plan as core_plan
from handeye_cli.core.board import Board
from handeye_cli.core.camera import CameraIntrinsics
from handeye_cli.core.errors import DataError, DetectionError, Metavar, UsageError, option
from handeye_cli.core.geometry import invert_transform, transform_from_pose_rotvec
from handeye_cli.core.kinematics import inverse_kinematics
from handeye_cli.core.low_dof import FixedComponent
from handeye_cli.core.model import TARGET_NAMES, TRANSFORM_NAMES, Detection, Observations
from handeye_cli.core.plan import Plan, PlanConstraints, PlanNoise, PlanSetup
from handeye_cli.core.projection import project_camera_points
from handeye_cli.core.records import record
from handeye_cli.core.threads import worker_count
from handeye_cli.io.atomic import atomic_write_bytes, refuse_overwriting_inputs
from handeye_cli.io.board_file import load_board
from handeye_cli.io.camera_file import load_camera
from handeye_cli.io.plan_file import write_plan, write_urscript
from handeye_cli.pipeline.plan_request import PlanKinematicsRequest, PlanRequest, StationChain
from handeye_cli.pipeline.simulate import PRINT_MARGIN_M, ImageQuality, perturb
from handeye_cli.pipeline.solve import DH_ANGLE_PRIOR_DEG, DH_LENGTH_PRIOR_MM, JOINT_OFFSET_PRIOR_DEG
from handeye_cli.vision.detect import detect_images, estimate_target2cam
from handeye_cli.vision.render import render_view
from handeye_cli.vision.targets import board_texture

Array = NDArray[np.float64]

#: The start pose's joint angles are found from these unless given (radians, base first):
#: a UR's usual working configuration (shoulder left, elbow up, wrist down), 90 degrees
#: at the shoulder, elbow and wrists.
REFERENCE_JOINTS_RAD = (0.0, -math.pi / 2, math.pi / 2, -math.pi / 2, -math.pi / 2, 0.0)
#: The prior 1-sigma of each parameter of a kinematic correction, as the solve takes it: the
#: kind -> the unit of the parameter (:attr:`~handeye_cli.core.plan.PlanKinematics.parameter_units`)
#: -> its 1-sigma in that unit (radians, metres).
KINEMATIC_PRIOR_SIGMA = {
    "joint-offsets": {"rad": math.radians(JOINT_OFFSET_PRIOR_DEG)},
    "dh": {"rad": math.radians(DH_ANGLE_PRIOR_DEG), "m": DH_LENGTH_PRIOR_MM * 1e-3},
}

#: What to relax when a constraint leaves too few stations: what it is, and the keywords
#: of :class:`~handeye_cli.core.plan.PlanConstraints` that set it.
_RELAX = {
    "in_view": ("the board wholly in view", f"{option('distance_m')} (further away) or {option('max_tilt_rad')}"),
    "distance": ("the camera-board distance", option("distance_m")),
    "tilt": ("the tilt against the board normal", option("max_tilt_rad")),
    "fill": ("the board's fill of the image", option("min_fill")),
    "travel": ("the travel from the start", option("max_travel_m")),
    "rotation": ("the rotation from the start", option("max_rotation_rad")),
    "workspace": ("the workspace box", option("workspace_m")),
    "min_motion": ("the minimum motion from the start", f"{option('max_travel_m')} or {option('max_rotation_rad')}"),
}
_FEWER = f"relax {option('max_travel_m')} or {option('max_rotation_rad')}, or plan fewer {option('stations')}"


#: Rounds of plan -> check on the robot -> replace the refused stations, at the most.
MAX_CHECK_ROUNDS = 12


@record(frozen=False)
class PlanOutcome:
    """What :func:`plan_capture` made: the plan and the files written."""

    plan: Plan
    written: list[Path]
    notes: list[str]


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
    inputs = request.inputs
    if request.start_tcp_pose is None:
        raise UsageError(f"give the TCP's start pose: {option('start_tcp_pose')}")
    gripper2base = transform_from_pose_rotvec(request.start_tcp_pose)
    hand2world = gripper2base if inputs.setup == "eye-in-hand" else invert_transform(gripper2base)
    x = None if inputs.cam2hand_pose is None else transform_from_pose_rotvec(inputs.cam2hand_pose)
    t = None if inputs.target2world_pose is None else transform_from_pose_rotvec(inputs.target2world_pose)
    if inputs.image is not None:
        target2cam = board_pose_from_image(inputs.image, board, camera)
        if x is not None:
            t = hand2world @ x @ target2cam
        elif t is not None:
            x = invert_transform(hand2world) @ t @ invert_transform(target2cam)
    assert x is not None and t is not None  # two of the three: PlanInputs checks it
    ps = PlanSetup(inputs.setup, gripper2base, x, t, board, camera)
    start = ps.target2cam_start
    centre = start[:3, :3] @ ps.board_centre + start[:3, 3]
    if centre[2] <= 0 or start[:3, 2] @ centre <= 0:
        where = "behind the camera" if centre[2] <= 0 else "facing away from the camera"
        raise DataError(
            f"at the start pose the board would be {where} ({centre[2] * 1000:.0f} mm along the optical axis): check "
            f"{option('start_tcp_pose')}, {option(TRANSFORM_NAMES[inputs.setup])} and "
            f"{option(TARGET_NAMES[inputs.setup])} (directions and units: docs/conventions.md)"
        )
    return ps


def _too_few_message(candidates: core_plan.Candidates, wanted: int, constraints: PlanConstraints) -> str:
    name = candidates.most_limiting()
    what, option = _RELAX[name]
    lo, hi = constraints.distance_range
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
        raise UsageError(f"the preview folder {folder} is a file, not a folder: check {option('preview_dir')}")
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise UsageError(f"cannot create the preview folder {folder}: {err.strerror or err}") from err
    texture = board_texture(ps.board, px_per_square=120)
    camera = replace(ps.camera, image_size=ps.image_size)

    def one(k: int) -> Path:
        img = render_view(texture, ps.board.size_m, plan.target2cam[k], camera, np.random.default_rng(k),
                          quality.style)
        ok, buf = cv2.imencode(".png", img)
        if not ok:  # pragma: no cover
            raise DataError(f"cannot encode the preview of station {k + 1}")
        path = folder / f"{k + 1}.png"
        atomic_write_bytes(path, buf.tobytes())
        return path

    n = len(plan.target2cam)
    with ThreadPoolExecutor(worker_count(jobs, n)) as pool:
        return list(pool.map(one, range(n)))


@record
class _Prior:
    """The component given to the prediction (:func:`handeye_cli.core.plan.prior_information`), and whether assumed."""

    fixed: FixedComponent | None
    assumed: bool = False


def plan_kinematics(request: PlanKinematicsRequest, gripper2base_start: Array) -> core_plan.PlanKinematics:
    """The kinematic correction as the core plans it: the start's joint angles found, the solve's priors.

    Raises
    ------
    DataError
        The model's arm cannot reach the start pose from the start joints given (or from
        :data:`REFERENCE_JOINTS_RAD`).
    """
    model = request.robot_model
    near = request.start_joints_rad
    if near is None:
        near = np.array(REFERENCE_JOINTS_RAD[:model.joint_count] + (0.0,) * (model.joint_count - 6))
    start = inverse_kinematics(model, gripper2base_start, near)
    if start is None:
        raise DataError(f"{model.name} does not reach the start pose from the joint angles "
                        f"{', '.join(f'{v:.3f}' for v in near)} rad: give the arm's joint angles at the start "
                        f"({option('start_joints_rad')}), or check the start pose and the robot model")
    names = core_plan.KINEMATIC_PARAMETER_SETS[request.kind].names(model)
    priors = KINEMATIC_PRIOR_SIGMA[request.kind]
    return core_plan.PlanKinematics(request.kind, model, start,
                                    np.array([priors[core_plan.parameter_unit(name)] for name in names]))


def _kinematic_candidates(candidates: core_plan.Candidates, kinematics: core_plan.PlanKinematics, wanted: int,
                          notes: list[str]) -> core_plan.Candidates:
    """The candidates the arm reaches away from singularities (:func:`~handeye_cli.core.plan.with_joint_angles`)."""
    kept = core_plan.with_joint_angles(candidates, kinematics)
    dropped = "; ".join(f"{n} {why}" for why, n in sorted(kept.dropped.items(), key=lambda kv: -kv[1]))
    notes.append(f"{kinematics.model.name}: {len(kept)} of the {len(candidates)} candidates have joint angles from "
                 f"the start's configuration" + (f" ({dropped}: dropped)" if dropped else ""))
    if len(kept) < wanted:
        raise UsageError(f"only {len(kept)} candidate stations are within the arm's reach away from singularities, "
                         f"{wanted} are needed: {_FEWER}, or start from a pose nearer the middle of the arm's reach")
    return kept


def _plan_stations(ps: PlanSetup, constraints: PlanConstraints, r: PlanRequest,
                   candidates: core_plan.Candidates, prior: _Prior,
                   kinematics: core_plan.PlanKinematics | None = None) -> Plan:
    try:
        return core_plan.plan_stations(ps, constraints, r.noise, candidates, r.search.stations, r.search.lever_m,
                                       prior.fixed, prior.assumed, kinematics)
    except ValueError as err:
        raise UsageError(f"{err}: {_FEWER}") from err


def _plan_checked(ps: PlanSetup, constraints: PlanConstraints, r: PlanRequest, candidates: core_plan.Candidates,
                  chain_check: Callable[[Array], StationChain], notes: list[str], prior: _Prior,
                  kinematics: core_plan.PlanKinematics | None = None) -> Plan:
    """Plan; let the robot order the chosen stations and check them as the chain it would move
    through; put them in that order (the prediction recomputed for it); drop the refused ones
    from the pool and plan again, until a chain passes."""
    refused: dict[str, int] = {}
    dropped: set[bytes] = set()
    checked: set[bytes] = set()
    pool = candidates
    for _ in range(MAX_CHECK_ROUNDS):
        plan = _plan_stations(ps, constraints, r, pool, prior, kinematics)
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
            notes.append("stations in the order the arm moves through them (the least time of the moves from the "
                         "start), each checked from the one before, as capture-plan checks them; the predicted "
                         "1-sigma after k stations is for that order")
            return ordered
        keep = np.array([g2b.tobytes() not in dropped for g2b in pool.gripper2base])
        if keep.sum() < r.search.stations:
            break
        pool = pool.subset(keep)
    raise UsageError(
        f"the robot refused {sum(refused.values())} of the {len(checked)} stations it checked and too few are left: "
        f"{_FEWER}, or start from a pose nearer the middle of the arm's reach"
    )


def _prior(ps: PlanSetup, constraints: PlanConstraints, fixed: FixedComponent | None, notes: list[str]) -> _Prior:
    """The component the prediction takes as given: the user's, or for a 4-axis arm the z with a default sigma.

    A 4-axis start must have its tool z along base z (:func:`handeye_cli.core.plan.four_axis_orientation`).
    """
    if constraints.robot_dof == 6:
        return _Prior(fixed)
    core_plan.four_axis_orientation(ps.gripper2base_start)
    fixed, assumed = core_plan.four_axis_prior(ps, fixed)
    what = fixed.describe(ps.setup)
    if assumed:
        notes.append(
            f"a 4-axis arm turns about base z only, so its motions leave {what} undetermined: the prediction "
            f"assumes it will be given to the solve with a 1-sigma of {fixed.sigma_m * 1000:g} mm (a measurement by "
            f"hand; give yours: {option('fixed', Metavar('z=VALUE_MM+-SIGMA_MM'))}), and its predicted 1-sigma is that"
        )
    else:
        notes.append(f"a 4-axis arm turns about base z only, so its motions leave {what} undetermined: the "
                     f"prediction takes the value given, {fixed.sigma_m * 1000:g} mm 1-sigma, as the solve will")
    return _Prior(fixed, assumed)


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
    r, inputs, outputs = request, request.inputs, request.outputs
    refuse_overwriting_inputs([(option("out"), outputs.out), (option("urscript"), outputs.urscript)],
                              [inputs.board_file, inputs.camera_file, inputs.image])
    board = load_board(inputs.board_file)
    camera = load_camera(inputs.camera_file)
    if camera.image_size is None:
        raise DataError(f"{inputs.camera_file} does not give the image size: add image_width and image_height")
    ps = resolve_plan_setup(r, board, camera)
    notes: list[str] = []
    constraints = replace(r.constraints, border_m=PRINT_MARGIN_M)
    prior = _prior(ps, constraints, inputs.fixed, notes)
    if constraints.distance_m is None:
        try:
            distance = core_plan.default_distance_range(board, camera, constraints.min_fill,
                                                        constraints.margin_px, PRINT_MARGIN_M)
        except ValueError as err:
            raise UsageError(f"{err}: lower {option('min_fill')} or give {option('distance_m')}") from err
        notes.append(f"camera-board distance {distance[0]:.2f}-{distance[1]:.2f} m: from the board's size and the "
                     f"field of view (the board just fits; it fills {constraints.min_fill:.0%})")
        constraints = replace(constraints, distance_m=distance)
    start_view = core_plan.station_figures(ps, constraints, ps.target2cam_start[None])
    if not start_view.in_view[0]:
        notes.append("the board is not wholly in view at the start pose (as the plan assumes it): check the "
                     "start pose and the board pose")
    candidates = core_plan.generate_candidates(ps, constraints, np.random.default_rng(r.search.seed))
    if len(candidates) < r.search.stations:
        raise UsageError(_too_few_message(candidates, r.search.stations, constraints))
    kinematics = None
    if r.kinematics is not None:
        kinematics = plan_kinematics(r.kinematics, ps.gripper2base_start)
        candidates = _kinematic_candidates(candidates, kinematics, r.search.stations, notes)
    if r.station_chain is None:
        plan = _plan_stations(ps, constraints, r, candidates, prior, kinematics)
    else:
        plan = _plan_checked(ps, constraints, r, candidates, r.station_chain, notes, prior, kinematics)
    sources = {"board_file": str(inputs.board_file), "camera_file": str(inputs.camera_file)}
    if inputs.image is not None:
        sources["image_file"] = str(inputs.image)
    written = [outputs.out]
    write_plan(outputs.out, plan, sources)
    if outputs.urscript is not None:
        write_urscript(outputs.urscript, plan, outputs.move, outputs.dwell_s, source=str(outputs.out))
        written.append(outputs.urscript)
    if outputs.preview_dir is not None:
        written += render_preview(plan, outputs.preview_dir)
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

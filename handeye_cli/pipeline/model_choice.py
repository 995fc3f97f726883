"""Choosing the model by held-out evidence: which intrinsics to trust, and whether to refine.

On rendered sessions the refinement through the whole chain is at the statistical limit.
On real sessions the robot's own pose error (1-4 mm per axis, systematic rather than
white) dominates, a camera file may lack the lens model, and a sigma test computed as if
the errors were white overstates the evidence. So the default solve asks the session
itself: each candidate model is solved on 4/5 of the images and predicts the other fifth
(5-fold, interleaved; the reprojection of the held-out images' corners through their
robot poses, the fold's transform, board pose and intrinsics). The default (``file``)
stays the model unless another predicts the held-out images better by more than
:data:`TOLERANCE` in RMS *and* significantly, image by image (better in more images
than chance allows: a one-sided sign test below :data:`SIGNIFICANCE`): a difference
the session's own noise could make is no evidence. Of the
models that pass, the one with the lowest held-out RMS is used. The candidates:

* ``file`` (the default): refined, the camera file's intrinsics, fx and fy refined only
  when the robot motions say they are off (the focal check,
  :func:`handeye_cli.pipeline.solve.focal_check_step`);
* ``fixed``: refined, the camera file's intrinsics as they are (no focal check: on a
  real robot, whose pose errors are systematic, the check's sigma can overstate the
  evidence);
* ``focal``: refined with fx, fy;
* ``pinhole``: refined with fx, fy, cx, cy;
* ``lens``: refined with the intrinsics and the distortion (the lens model);
* ``closed-form``: Daniilidis' closed form, no refinement.

The folds are not solved one by one (6 candidates x 5 folds of refinements cost 15-20
refinements): the default is refined once on all the images (the solve's own refinement,
kept as the answer when the default stays), and every refined candidate's fold is one
Gauss-Newton step from there (:func:`handeye_cli.core.refine.leave_out_prediction`:
the normal equations built once, each fold's images' terms taken out). Per image its
held-out error is within 1% of the solved fold's on synthetic sessions, and much closer
between candidates that are close, where it matters; the closed form's folds are solved
(cheap). Where the approximate figures leave the rule's decision in doubt (a ratio
within :data:`SCREEN_BAND` of ``1 - TOLERANCE``, a sign test's p within a factor
:data:`SCREEN_P_FACTOR` of :data:`SIGNIFICANCE`, two passing models close), the folds of
those models and of the default are solved, and their figures replace the approximate
ones; each of those fold solves starts its refinement from the default's on all the images
(:func:`held_out_errors`: the same fold optimum in about half the iterations). On the 4
shared real sessions and the 240 rendered ones of ``benchmarks/accuracy.py`` the pick is the one every fold solved gives
(``benchmarks/model_choice.py``; exact folds ran in 2 and 22 of them). The comparison
costs about a quarter of one refinement at 20 images. The note (``~``) and the result
file (``approximate``) say which figures are approximate; ``choose_model(...,
exact=True)`` solves every fold.

``--fixed-intrinsics``, ``--refine-intrinsics``, ``--no-refine`` and ``--method`` choose
the model explicitly and skip the comparison.

The kinematic correction (issue 30): with ``SolveOptions(kinematics="auto")`` and a robot
model, the intrinsics are chosen as above without correction, then
:func:`choose_kinematics` compares no correction with each correction the refinement
knows (``solve.KINEMATICS``), the intrinsics held as chosen: the same folds, a held-out
image predicted through its joint angles with the fold's kinematic parameters (its
pose corrected by ``J_i p``), the folds approximated by one Gauss-Newton step from the
solve without correction (exact folds for close calls). A correction is used only when
it beats no correction (and any simpler correction) by the rule above; so a session
whose robot model is exact keeps the answer it has without ``kinematics``. A correction
named explicitly is not second-guessed.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from dataclasses import field, replace
from typing import Protocol

import numpy as np

from handeye_cli.core import daniilidis
from handeye_cli.core.camera import CameraIntrinsics
from handeye_cli.core.errors import SolveError, option
from handeye_cli.core.geometry import rotation_from_rotvec, stack_transforms
from handeye_cli.core.model import MIN_POSES, Observations
from handeye_cli.core.numeric import complement, distinct_sorted, index_mask
from handeye_cli.core.records import record
from handeye_cli.core.refine import (
    CandidateModel,
    RefineProblem,
    RefineSettings,
    RefineStart,
    held_out_squared_error,
    image_noise_from_pnp,
    leave_out_prediction,
    refine_chain,
)
from handeye_cli.pipeline.closed_form import closed_form, daniilidis_folds
from handeye_cli.pipeline.figures import format_figure
from handeye_cli.pipeline.observe import subset_observations
from handeye_cli.pipeline.solve_options import NO_CORRECTION  # the reference every correction must beat


class FoldAnswer(Protocol):
    """What the comparison reads of a solve: a :class:`~handeye_cli.core.model.CalibrationResult`
    has it, and so has :func:`handeye_cli.pipeline.solve.solve_fold`'s answer (no residuals, no budget)."""

    @property
    def transform(self) -> np.ndarray:
        """(4, 4) the hand-eye transform X (``cam2gripper`` or ``cam2base``), metres."""

    @property
    def target(self) -> np.ndarray:
        """(4, 4) ``target2world``, metres."""

    @property
    def camera(self) -> CameraIntrinsics:
        """The intrinsics of the answer."""

    @property
    def refinement(self) -> Mapping[str, object]:
        """The ``refinement:`` figures (empty when not refined)."""

    @property
    def method(self) -> str:
        """The closed form's method, ``+refined`` when refined."""


#: A solver: :func:`handeye_cli.pipeline.solve.solve_fold` or
#: :func:`~handeye_cli.pipeline.solve.solve_observations` (passed in, since the solve calls this module).
Solver = Callable[[Observations, object], FoldAnswer]

#: The candidates: name -> (refine, refine_intrinsics, focal check).
MODELS: dict[str, tuple[bool, bool | str, bool]] = {
    "file": (True, False, True),
    "fixed": (True, False, False),
    "focal": (True, "focal", False),
    "pinhole": (True, "pinhole", False),
    "lens": (True, "all", False),
    "closed-form": (False, False, False),
}
#: What each candidate is, for the user.
MODEL_TEXT = {
    "file": "refined, camera file with the focal check",
    "fixed": "refined, camera file as is",
    "focal": "refined with fx, fy",
    "pinhole": "refined with fx, fy, cx, cy",
    "lens": "refined with intrinsics and distortion",
    "closed-form": "closed form, not refined",
}
#: Another model replaces the camera file as is only when its held-out RMS is lower by
#: more than this fraction ...
TOLERANCE = 0.01
#: ... and it predicts more of the images better than a coin would: the one-sided sign
#: test on the per-image errors (paired, image by image) must give p below this. Robust
#: to a fold that goes wrong on few images (one image's huge error is one vote). On the
#: rendered sample (calib_data/, true intrinsics) the closed form's held-out RMS is 2.7%
#: lower than the refinement's by chance (better in 11 of 20 images, p 0.41), while the
#: refinement is the more accurate against the truth; on rosi_charuco (no lens model in
#: its camera file) refining the distortion predicts 2.4 times better.
SIGNIFICANCE = 0.05


def sign_test_p(errors: np.ndarray, reference: np.ndarray) -> float:
    """One-sided sign test: the chance of ``errors`` beating ``reference`` in at least as
    many images as they do, if each image were a fair coin (exact ties left out)."""
    diff = np.asarray(errors, dtype=float) - np.asarray(reference, dtype=float)
    wins, n = int(np.sum(diff < 0)), int(np.sum(diff != 0))
    if n == 0:
        return 1.0
    from math import comb

    return float(sum(comb(n, k) for k in range(wins, n + 1)) / 2.0**n)


FOLDS = 5
#: The approximate comparison (one Gauss-Newton step per fold) decides a model by itself
#: only when its RMS ratio to ``file``'s is farther than this from ``1 - TOLERANCE`` ...
SCREEN_BAND = 0.005
#: ... or its sign test's p is this factor below or above :data:`SIGNIFICANCE` (at 20
#: images p crosses 0.05 between 14 and 15 images of 20 better); else its folds and
#: ``file``'s are solved exactly.
SCREEN_P_FACTOR = 4.0
#: The comparison looks at most at this many images (evenly spread over the session),
#: so that its cost stays bounded on large sessions.
MAX_IMAGES = 30
#: The Levenberg-Marquardt damping an exact fold's refinement starts with when it starts from
#: the solve on all the images (:func:`held_out_errors`). That start is near the fold's optimum,
#: where Gauss-Newton steps converge in 3-4 iterations; with the closed form's damping (1e-3,
#: shrinking by 3 per step) the same start takes as many iterations as the closed form, 6-9:
#: the damping, not the distance, sets their count (folds of the 300- and 50-image speed sessions).
FOLD_DAMPING = 1e-9
#: A camera file without a lens model is pointed out when refining the distortion
#: predicts held-out images this many times better than the file.
UNMODELLED_LENS_FACTOR = 1.3


@record
class ModelChoice:
    """The held-out comparison of the candidate models.

    Attributes
    ----------
    chosen : the model used (a key of :data:`MODELS`).
    held_out_rms_px : model -> RMS over every corner of the held-out images, pixels
        (``inf`` where a fold could not be solved).
    folds, images : how the comparison was made.
    seconds : what it cost (not counting the default's refinement on all images when the
        caller passed it: the solve's answer when the default stays).
    warnings : what the user should know.
    unusable : model -> why it could not be compared (a fold could not be solved, or
        its intrinsics give an image no board pose); such a model is never chosen.
    approximate : the models whose folds were not solved but approximated (one
        Gauss-Newton step per fold from the solve on all compared images,
        :func:`approximate_errors`); the others' folds were solved.
    """

    chosen: str
    held_out_rms_px: dict[str, float]
    folds: int
    images: int
    seconds: float
    warnings: list[str] = field(default_factory=list)
    unusable: dict[str, str] = field(default_factory=dict)
    approximate: list[str] = field(default_factory=list)

    def note(self) -> str:
        """One line for the user: what was chosen and what each model predicted (``~``: approximated)."""
        ranked = sorted(((m, v) for m, v in self.held_out_rms_px.items() if m not in self.unusable),
                        key=lambda kv: kv[1])
        figures = "; ".join(f"{MODEL_TEXT[m]} {'~' if m in self.approximate else ''}{format_figure(v)} px"
                            for m, v in ranked)
        dropped = "".join(f"; not usable: {MODEL_TEXT[m]} ({why})" for m, why in self.unusable.items())
        how = ", ~: folds approximated by a Gauss-Newton step from the solve on all images" if self.approximate else ""
        return (
            f"model chosen by held-out prediction ({self.folds}-fold over {self.images} images{how}, "
            f"{self.seconds:.2f} s): {MODEL_TEXT[self.chosen]}; held-out RMS: {figures or 'none'}{dropped}"
        )

    def as_mapping(self) -> dict[str, object]:
        return {
            "chosen": self.chosen,
            "folds": self.folds,
            "images": self.images,
            "held_out_rms_px": rounded_px(self.held_out_rms_px),
            "approximate": list(self.approximate),
        }


def rounded_px(figures: Mapping[str, float]) -> dict[str, float | None]:
    """Held-out figures (px) for a result file: rounded to 1e-6 px, None where not finite."""
    return {m: (None if not np.isfinite(v) else round(float(v), 6)) for m, v in figures.items()}


def applies(obs: Observations, options: object) -> bool:
    """Whether the default solve compares models: nothing chose one explicitly, and the
    intrinsics come from a camera file (not calibrated from these very images)."""
    return bool(
        getattr(options, "choose_model", False)
        and getattr(options, "refine", False)
        and getattr(options, "refine_intrinsics", False) in (False, "none")
        and getattr(options, "check_focal_length", False)
        and getattr(options, "method", "") == "daniilidis"
        and obs.camera.source == "file"
        and enough_images(len(obs.images))
    )


def enough_images(n: int, folds: int = FOLDS) -> bool:
    """Whether ``folds``-fold prediction leaves enough images in every training set."""
    k = min(folds, n)
    return k >= 2 and n - (-(-n // k)) >= MIN_POSES + 1


def options_for(model: str, options: object) -> object:
    """``options`` with the candidate ``model``'s refinement settings."""
    refine, intrinsics, focal_check = MODELS[model]
    return replace(options, refine=refine, refine_intrinsics=intrinsics,  # type: ignore[type-var]
                   check_focal_length=focal_check, choose_model=False)


def held_out_errors(
    obs: Observations, options: object, folds: int, solve: Solver, start: FullSolve | None = None,
    images: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Per image, the summed squared corner error (px^2) and the corner count, as predicted
    by the solve of the fold that did not see it (exact: every fold solved).

    ``start``: each fold's refinement starts from this solve on a superset of the images (its
    X, target pose and the robot corrections of the fold's images; ``images``: the indices of
    ``obs``'s images among those it was solved on, default the same images) instead of the
    fold's closed form (``SolveOptions.refine_start``): the same fold optimum, to the
    refinement's stopping test, in fewer iterations. Everything else of the fold's solve
    (its closed form and the cost the refinement must beat, the focal check) is as without.
    """
    from handeye_cli.pipeline.predict import check_images  # not at import: exact folds only

    n = len(obs.images)
    sq, count = np.zeros(n), np.zeros(n)
    images = np.arange(n) if images is None else np.asarray(images)
    for test in folds_of(n, folds):
        train = complement(n, test)
        warm = None if start is None else _start_from(start, images[train])
        sol = solve(subset_observations(obs, train), replace(options, refine_start=warm))  # type: ignore[type-var]
        held = subset_observations(obs, test)
        if sol.camera is not obs.camera:
            held = replace(held, camera=sol.camera)
        for k, check in zip(test, check_images(held, sol.transform, sol.target)):
            sq[k], count[k] = float(np.sum(check.errors_px**2)), len(check.errors_px)
    return sq, count


@record
class FullSolve:
    """The default model (``file``) solved on all the images: where the approximate
    comparison starts from.

    Attributes
    ----------
    transform, target : (4, 4) the refined hand-eye transform and ``target2world``.
    camera : the intrinsics it used (the camera file's, or with fx, fy refined by the focal check).
    robot_sigma_mm, robot_sigma_deg : the robot noise levels it estimated (per axis).
    robot_corrections : (N, 6) its robot pose corrections (m, rad, TCP frame) of the
        images, or None (then estimated again).
    """

    transform: np.ndarray
    target: np.ndarray
    camera: CameraIntrinsics
    robot_sigma_mm: float
    robot_sigma_deg: float
    robot_corrections: np.ndarray | None = None

    @classmethod
    def from_solve(cls, transform: np.ndarray, target: np.ndarray, camera: CameraIntrinsics,
                   refinement: Mapping[str, object], refined: bool,
                   robot_corrections: np.ndarray | None = None) -> FullSolve | None:
        """From a solve's answer and its ``refinement`` figures; None when the answer is not
        refined (the closed form kept)."""
        if not refined or "robot_sigma_mm" not in refinement:
            return None
        return cls(np.asarray(transform), np.asarray(target), camera,
                   float(refinement["robot_sigma_mm"]), float(refinement["robot_sigma_deg"]),  # type: ignore[arg-type]
                   robot_corrections)


def _start_from(full: FullSolve, images: np.ndarray) -> RefineStart:
    """Where a refinement of ``images`` (indices into those ``full`` was solved on) starts from
    ``full``: its X, target pose and those images' robot corrections, with :data:`FOLD_DAMPING`."""
    corrections = None if full.robot_corrections is None else np.asarray(full.robot_corrections)[images]
    return RefineStart(full.transform, full.target, corrections, damping=FOLD_DAMPING)


def folds_of(n: int, folds: int) -> list[np.ndarray]:
    """The held-out images of each of ``folds`` interleaved folds of ``n`` images."""
    return [np.arange(f, n, folds) for f in range(folds)]


def refine_problem(obs: Observations, camera: CameraIntrinsics) -> tuple[RefineProblem, float]:
    """The refinement's problem on ``obs`` through ``camera``, and its corner noise level (px)
    from the board-pose fits (:func:`~handeye_cli.core.refine.image_noise_from_pnp`), as the solve builds them."""
    pixel_sigma, scale = image_noise_from_pnp(obs.pnp_rms_px, [len(d.corner_ids) for d in obs.detections])
    problem = RefineProblem(obs.setup, obs.gripper2base, [d.object_points for d in obs.detections],
                            [d.image_points for d in obs.detections], camera.camera_matrix, camera.dist_coeffs,
                            image_noise_scale=scale)
    return problem, pixel_sigma


def approximate_errors(
    obs: Observations, full: FullSolve, folds: int, models: list[str], images: np.ndarray | None = None
) -> dict[str, np.ndarray | None]:
    """Per image, the summed squared corner error (px^2) of each refined model in ``models``,
    as predicted by its fold: one Gauss-Newton step from ``full`` per fold instead of a
    solve (:func:`handeye_cli.core.refine.leave_out_prediction`); None where that step is
    singular.

    The noise levels are those the exact fold solves use: the robot's from ``full``, the
    corners' from the board-pose fits. ``images``: the indices of ``obs``'s images into
    those ``full`` was solved on (default: the same images).
    """
    problem, pixel_sigma = refine_problem(obs, full.camera)
    settings = RefineSettings(pixel_sigma, full.robot_sigma_mm * 1e-3, float(np.deg2rad(full.robot_sigma_deg)))
    candidates = {}
    for model in models:
        _, intrinsics, _ = MODELS[model]
        camera = full.camera if model == "file" else obs.camera
        candidates[model] = CandidateModel(intrinsics, camera.camera_matrix, camera.dist_coeffs)
    corrections = full.robot_corrections
    if corrections is not None and images is not None:
        corrections = corrections[images]
    return leave_out_prediction(problem, full.transform, full.target, settings, folds_of(len(obs.images), folds),
                                candidates, corrections)


def closed_form_errors(obs: Observations, folds: int, method: str) -> np.ndarray:
    """Per image, the summed squared corner error (px^2) of the closed form (unrefined) solved
    on the other folds: what :func:`held_out_errors` gives for ``closed-form``, without the
    rest of a solve."""
    n = len(obs.images)
    hand2world, target2cam = obs.hand2world, obs.target2cam
    pairs = motions = None
    if method == "daniilidis" and daniilidis.pair_count(n) <= daniilidis.MAX_MOTION_PAIRS:
        # every pair's motion once: a fold's are those of its training images' pairs, in the order
        # motion_pairs gives them (all pairs i < j of a fold, as they are all pairs of the images)
        a, b, pairs = daniilidis.motions_from_poses(hand2world, target2cam)
    tests = folds_of(n, folds)
    answers = None if pairs is None else daniilidis_folds(hand2world, target2cam, a, b, pairs, tests)
    if answers is None:  # one fold at a time (a fold's closed form says what is wrong with it)
        answers = []
        for test in tests:
            train = complement(n, test)
            if pairs is not None:
                in_train = ~index_mask(n, test)[pairs].any(axis=1)  # neither image of the pair held out
                motions = a[in_train], b[in_train]
            answers.append(closed_form(method, hand2world[train], target2cam[train], motions)[:2])
    estimates = [(test, x, target) for test, (x, target) in zip(tests, answers)]
    return held_out_squared_error(refine_problem(obs, obs.camera)[0], estimates)


def _decide(rms: dict[str, float], per_image: dict[str, np.ndarray]) -> str:
    """The model the rule of the module docstring picks from held-out figures."""
    chosen = "file"
    if "file" in per_image:
        for model, mse in per_image.items():
            better = _beats(rms[model], rms["file"], mse, per_image["file"])
            if better and rms[model] < rms[chosen]:
                chosen = model
    elif per_image:
        chosen = min(per_image, key=lambda m: rms[m])
    return chosen


def _close_calls(rms: dict[str, float], per_image: dict[str, np.ndarray]) -> list[str]:
    """The models whose approximate figures leave the rule's decision on them in doubt.

    A model is a close call when neither of the rule's two tests clearly fails and not
    both clearly pass: its RMS ratio to ``file``'s within :data:`SCREEN_BAND` of
    ``1 - TOLERANCE``, or its sign test's p within a factor :data:`SCREEN_P_FACTOR` of
    :data:`SIGNIFICANCE`; or when it clearly passes and another clearly passing model's
    RMS is within :data:`SCREEN_BAND` of its own (the lowest is chosen). A model whose
    RMS is more than :data:`SCREEN_BAND` above one that clearly passes is no close call
    (it is not chosen either way).
    """
    if "file" not in per_image:
        return list(per_image)
    close, passing = [], []
    for model, mse in per_image.items():
        if model == "file":
            continue
        verdict = _verdict(rms[model], rms["file"], mse, per_image["file"])
        if verdict == "pass":
            passing.append(model)
        elif verdict == "doubt":
            close.append(model)
    for model in passing:
        if any(other != model and abs(rms[other] / rms[model] - 1.0) < SCREEN_BAND for other in passing):
            close.append(model)
    if passing:  # a model well above one that clearly passes is not chosen, whether it passes or not
        best = min(rms[m] for m in passing)
        close = [m for m in close if rms[m] < best * (1.0 + SCREEN_BAND)]
    return close


def choose_model(obs: Observations, options: object, solve: Solver, folds: int = FOLDS,
                 full: FullSolve | None = None, exact: bool = False) -> ModelChoice:
    """Compare the candidate models on held-out images; see the module docstring.

    ``obs`` are the images the solve keeps (after the bad-pose search); the comparison's
    fold solves skip that search and the convention checks, and fix the robot noise
    levels to those the default finds on the compared images, so that only the model
    differs (and no fold repeats the noise estimation).

    Unless ``exact``, the refined models' folds are approximated (:func:`approximate_errors`:
    one Gauss-Newton step per fold from ``full``, the default solved on all of ``obs`` by
    the caller, else solved here on the compared images); the models whose approximate
    figures leave the decision in doubt (:func:`_close_calls`) are then compared by exact
    folds, with ``file``'s exact folds. The closed form's folds are always exact (cheap).
    ``exact``: every fold of every candidate solved.
    """
    start = time.perf_counter()
    n = len(obs.images)
    idx = distinct_sorted(np.linspace(0, n - 1, min(n, MAX_IMAGES)).astype(int))
    sub = subset_observations(obs, idx)
    k = min(folds, len(sub.images))
    base = replace(options, keep_all=True, check_conventions=False, refine_start=None)  # type: ignore[type-var]

    own: list[FoldAnswer] = []

    def default_here() -> FoldAnswer:
        """The default (``file``) solved on these images, once."""
        if not own:
            own.append(solve(sub, options_for("file", base)))
        return own[0]

    def fixed_noise() -> object:
        """The fold solves' options: the noise levels the default finds on these images are
        fixed in every fold, so that only the model differs (and no fold repeats the estimation)."""
        if full is not None and len(idx) == n:  # the default solved on these very images
            return replace(base, robot_sigma_mm=full.robot_sigma_mm, robot_sigma_deg=full.robot_sigma_deg)
        if own:
            info = own[0].refinement
        else:  # the noise levels are the refinement's, estimated before the focal check: the camera
            # file as is gives them without the check's cost; started from ``full`` where it was solved
            # on more images (its noise rounds then start near their optimum)
            warm = None if full is None or full_images is None else _start_from(full, full_images)
            info = solve(sub, replace(options_for("fixed", base), refine_start=warm)).refinement  # type: ignore[type-var]
        if not info:
            return base
        return replace(base, robot_sigma_mm=float(info["robot_sigma_mm"]),  # type: ignore[arg-type]
                       robot_sigma_deg=float(info["robot_sigma_deg"]))  # type: ignore[arg-type]

    full_images: np.ndarray | None = idx  # the compared images among those ``full`` was solved on
    if full is None and not exact:
        full_images, default = None, default_here()
        full = FullSolve.from_solve(default.transform, default.target, default.camera, default.refinement,
                                    default.method.endswith("+refined"))
    # the focal check's decision: the caller's, unless the exact comparison runs on fewer images
    camera = full.camera if full is not None and (len(idx) == n or not exact) else default_here().camera
    # without a focal refinement on these images the focal check is the camera file as is
    same_as_fixed = "focal refined" not in camera.source
    models = [m for m in MODELS if not (m == "fixed" and same_as_fixed)]
    errors: dict[str, tuple[np.ndarray, np.ndarray] | str] = {}
    count = np.array([float(len(d.corner_ids)) for d in sub.detections])
    approximate: list[str] = []
    if not exact and full is not None:
        refined = [m for m in models if MODELS[m][0]]
        for model, sq in approximate_errors(sub, full, k, refined, full_images).items():
            if sq is not None:
                errors[model] = (sq, count)
                approximate.append(model)
        try:
            errors["closed-form"] = (closed_form_errors(sub, k, getattr(options, "method", "daniilidis")), count)
        except SolveError as err:  # a fold's motions do not determine the transform
            errors["closed-form"] = str(err)
        rms, per_image, _ = _figures(errors)
        redo = [m for m in models if m not in errors] + _close_calls(rms, per_image)
        redo = [m for m in models if m in redo or (m == "file" and redo)]  # exact ones are compared with file's exact
    else:
        redo = models
    fold_options = fixed_noise() if redo else base
    for model in redo:
        if model == "closed-form" and model in errors and getattr(options, "fixed", None) is None:
            continue  # closed_form_errors is already the exact folds' figures (the solve adds nothing to them)
        try:
            errors[model] = held_out_errors(sub, options_for(model, fold_options), k, solve, full, full_images)
        except SolveError as err:  # a fold not solved, or intrinsics that give an image no board pose
            errors[model] = str(err)
        if model in approximate:
            approximate.remove(model)
    if "fixed" not in models and "file" in errors:
        errors["fixed"] = errors["file"]
        if "file" in approximate:
            approximate.append("fixed")
    rms, per_image, unusable = _figures(errors)
    chosen = _decide(rms, per_image)
    warnings = []
    dist = np.asarray(obs.camera.dist_coeffs, dtype=float)
    lens_better = {"lens", "file"} <= per_image.keys() and rms["lens"] * UNMODELLED_LENS_FACTOR < rms["file"]
    if not np.any(dist) and lens_better:
        warnings.append(
            f"the camera file has no lens distortion model, and the images show one: with the distortion refined "
            f"the solve predicts held-out images at {format_figure(rms['lens'], 2)} px against "
            f"{format_figure(rms['file'], 2)} px with the file as is; calibrate the camera (handeye intrinsics "
            f"on a session of board images, or {option('refine_intrinsics', 'all')})"
        )
    ordered = {m: rms[m] for m in MODELS if m in rms}
    return ModelChoice(chosen, ordered, k, len(sub.images), time.perf_counter() - start, warnings,
                       {m: unusable[m] for m in MODELS if m in unusable},
                       [m for m in MODELS if m in approximate])


def _figures(
    errors: dict[str, tuple[np.ndarray, np.ndarray] | str],
) -> tuple[dict[str, float], dict[str, np.ndarray], dict[str, str]]:
    """Held-out RMS (px), per-image mean squared error (px^2) of the usable models, and why the others are not."""
    rms: dict[str, float] = {}
    per_image: dict[str, np.ndarray] = {}
    unusable: dict[str, str] = {}
    for model, got in errors.items():
        if isinstance(got, str):
            rms[model], unusable[model] = float("inf"), got
            continue
        sq, count = got
        with np.errstate(over="ignore", invalid="ignore"):
            rms[model] = float(np.sqrt(sq.sum() / count.sum()))
            mse = sq / count
        if not (np.isfinite(rms[model]) and np.all(np.isfinite(mse))):
            rms[model], unusable[model] = float("inf"), "its held-out prediction overflows"
            continue
        per_image[model] = mse
    return rms, per_image, unusable


# ---------------------------------------------------------------------------------------------
# The kinematic correction: whether the robot model's error is estimated (issue 30)

#: The default's refinement without correction, when the intrinsics choice kept the closed
#: form: a reference a correction must beat as well (what the correction adds, not the refinement).
REFINED_NO_CORRECTION = "none, refined"
#: Kinematic Jacobians and prior sigmas of a correction kind on some observations:
#: ``(obs, kind) -> ((N, 6, P), (P,))`` (:func:`handeye_cli.pipeline.solve.kinematic_terms`,
#: passed in since the solve calls this module).
KinematicTerms = Callable[[Observations, str], tuple[np.ndarray, np.ndarray]]


@record
class KinematicChoice:
    """The held-out comparison of no kinematic correction with the corrections.

    Attributes
    ----------
    chosen : :data:`NO_CORRECTION` or the correction used (a kind of ``solve.KINEMATICS``).
    compared : the candidates, simplest first (:data:`NO_CORRECTION`, then the corrections).
    held_out_rms_px : candidate -> RMS over every corner of the held-out images, pixels
        (``inf`` where it could not be compared).
    intrinsics : what the intrinsics were in every candidate (those of the solve without
        correction: the chosen intrinsics model's).
    folds, images, seconds : how the comparison was made and what it cost.
    approximate : the candidates whose folds were approximated (one Gauss-Newton step from
        the solve without correction); the others' were solved.
    unusable : candidate -> why it could not be compared (never chosen).
    """

    chosen: str
    compared: list[str]
    held_out_rms_px: dict[str, float]
    intrinsics: str
    folds: int
    images: int
    seconds: float
    approximate: list[str] = field(default_factory=list)
    unusable: dict[str, str] = field(default_factory=dict)

    def note(self) -> str:
        """One line for the user: what was compared, the held-out figures, what was chosen (``~``: approximated)."""
        figures = "; ".join(
            f"{m} {'~' if m in self.approximate else ''}{format_figure(self.held_out_rms_px[m])} px"
            for m in self.compared if m not in self.unusable)
        dropped = "".join(f"; not usable: {m} ({why})" for m, why in self.unusable.items())
        how = ", ~: folds approximated by a Gauss-Newton step from the solve without correction" \
            if self.approximate else ""
        return (
            f"kinematic correction chosen by held-out prediction ({self.folds}-fold over {self.images} images, "
            f"{self.intrinsics}{how}, {self.seconds:.2f} s): {self.chosen}; held-out RMS: {figures}{dropped}"
        )

    def as_mapping(self) -> dict[str, object]:
        return {
            "chosen": self.chosen,
            "compared": list(self.compared),
            "intrinsics": self.intrinsics,
            "folds": self.folds,
            "images": self.images,
            "held_out_rms_px": rounded_px(self.held_out_rms_px),
            "approximate": list(self.approximate),
        }


def _verdict(rms: float, reference_rms: float, mse: np.ndarray, reference_mse: np.ndarray) -> str:
    """How approximate figures of a model compare with a reference's under the rule of
    :func:`_beats`: ``"pass"`` or ``"fail"`` (clearly, beyond :data:`SCREEN_BAND` and
    :data:`SCREEN_P_FACTOR`), else ``"doubt"``."""
    ratio, p = rms / reference_rms, sign_test_p(mse, reference_mse)
    if ratio > 1.0 - TOLERANCE + SCREEN_BAND or p > min(SIGNIFICANCE * SCREEN_P_FACTOR, 0.5):
        return "fail"
    if ratio < 1.0 - TOLERANCE - SCREEN_BAND and p < SIGNIFICANCE / SCREEN_P_FACTOR:
        return "pass"
    return "doubt"


def _beats(rms: float, reference_rms: float, mse: np.ndarray, reference_mse: np.ndarray) -> bool:
    """The rule: held-out RMS lower than the reference's by more than :data:`TOLERANCE`, and
    better image by image than chance allows (sign test p below :data:`SIGNIFICANCE`)."""
    return bool(rms < reference_rms * (1.0 - TOLERANCE) and sign_test_p(mse, reference_mse) < SIGNIFICANCE)


def decide_kinematics(rms: dict[str, float], per_image: dict[str, np.ndarray], compared: list[str]) -> str:
    """The candidate the kinematic rule picks (see :func:`choose_kinematics`).

    A correction is a candidate only when it beats no correction (and
    :data:`REFINED_NO_CORRECTION` where compared) by the whole rule, the sign test
    included: that keeps an exact model's session uncorrected. Among the candidates, one
    replaces the choice so far (simplest first) when it beats it by the whole rule, or when
    its held-out RMS is lower by more than :data:`TOLERANCE`: between two corrections that
    both predict clearly better than none, the one that predicts better is the one whose
    model is nearer the arm's (the joint offsets cannot represent link errors, and a session
    of 20 images may not give the sign test its significance between the two).
    """
    chosen = NO_CORRECTION
    if chosen not in per_image:
        return chosen
    references = [m for m in (NO_CORRECTION, REFINED_NO_CORRECTION) if m in per_image]
    for kind in compared[1:]:
        if kind == REFINED_NO_CORRECTION or kind not in per_image:
            continue
        if not all(_beats(rms[kind], rms[ref], per_image[kind], per_image[ref]) for ref in references):
            continue
        if chosen == NO_CORRECTION or _beats(rms[kind], rms[chosen], per_image[kind], per_image[chosen]) or \
                rms[kind] < rms[chosen] * (1.0 - TOLERANCE):
            chosen = kind
    return chosen


def _kinematic_doubts(rms: dict[str, float], per_image: dict[str, np.ndarray], compared: list[str]) -> bool:
    """Whether approximate figures leave a comparison the kinematic rule can make in doubt
    (a correction against no correction or a simpler correction)."""
    usable = [m for m in compared if m in per_image]
    return any(_verdict(rms[kind], rms[ref], per_image[kind], per_image[ref]) == "doubt"
               for k, kind in enumerate(usable) if kind != REFINED_NO_CORRECTION for ref in usable[:k])


def _corrected(problem: RefineProblem, jacobians: np.ndarray | None, params: np.ndarray | None) -> RefineProblem:
    """``problem`` with its robot poses corrected by ``J_i p`` (the parameters' share alone), if any."""
    if jacobians is None or params is None:
        return problem
    delta = jacobians @ params  # (N, 6): m, rad, TCP frame, as core.refine corrects a pose
    moves = stack_transforms(rotation_from_rotvec(delta[:, 3:]).reshape(-1, 3, 3), delta[:, :3])
    return replace(problem, gripper2base=np.asarray(problem.gripper2base) @ moves)


def kinematic_held_out_errors(obs: Observations, full: FullSolve, refine_intrinsics: bool | str, folds: int,
                              terms: tuple[np.ndarray, np.ndarray] | None,
                              images: np.ndarray | None = None) -> np.ndarray:
    """Per image, the summed squared corner error (px^2) of a candidate solved on the other folds.

    Each fold is refined (:func:`~handeye_cli.core.refine.refine_chain`, from ``full``'s X,
    target pose and robot corrections (``images``: the indices of ``obs``'s images among those
    ``full`` was solved on, default the same), with :data:`FOLD_DAMPING`, its noise levels fixed
    and ``refine_intrinsics`` free from ``full.camera``) on the images outside it, with the
    kinematic parameters of ``terms`` (Jacobians (N, 6, P) and prior sigmas (P,) of every image
    of ``obs``; None: no correction). A held-out image is
    predicted through its robot pose corrected by ``J_i p`` with the fold's parameters p (its
    own correction at its prior mean, 0), the fold's X, target pose and intrinsics.

    Raises
    ------
    SolveError
        A fold's refinement does not give finite numbers.
    """
    n = len(obs.images)
    problem, pixel_sigma = refine_problem(obs, full.camera)
    settings = RefineSettings(pixel_sigma, full.robot_sigma_mm * 1e-3, float(np.deg2rad(full.robot_sigma_deg)),
                              refine_intrinsics=refine_intrinsics, estimate_noise=False, compare_start=False)
    jacobians = None if terms is None else terms[0]
    sq = np.zeros(n)
    images = np.arange(n) if images is None else np.asarray(images)
    for test in folds_of(n, folds):
        train = complement(n, test)
        train_problem = _problem_subset(problem, train)
        if terms is not None:
            train_problem = replace(train_problem, kinematic_jacobians=terms[0][train], kinematic_prior_sigma=terms[1])
        fold = refine_chain(train_problem, full.transform, full.target, settings, _start_from(full, images[train]))
        if not (np.all(np.isfinite(fold.x)) and np.all(np.isfinite(fold.target))):
            raise SolveError("a fold's refinement did not give finite numbers")
        held = replace(_problem_subset(problem, test), camera_matrix=fold.camera_matrix, dist_coeffs=fold.dist_coeffs)
        held = _corrected(held, None if jacobians is None else jacobians[test], fold.kinematic_params)
        sq[test] = held_out_squared_error(held, [(np.arange(len(test)), fold.x, fold.target)])
    return sq


def _problem_subset(problem: RefineProblem, images: np.ndarray) -> RefineProblem:
    """``problem`` restricted to ``images`` (indices)."""
    scale = problem.image_noise_scale
    return replace(problem, gripper2base=np.asarray(problem.gripper2base)[images],
                   object_points=[problem.object_points[i] for i in images],
                   image_points=[problem.image_points[i] for i in images],
                   image_noise_scale=None if scale is None else np.asarray(scale)[images])


def choose_kinematics(obs: Observations, full: FullSolve, refine_intrinsics: bool | str, intrinsics: str,
                      kinds: tuple[str, ...], terms: KinematicTerms, folds: int = FOLDS,
                      exact: bool = False, unrefined_method: str | None = None) -> KinematicChoice:
    """Compare no kinematic correction with each correction of ``kinds`` on held-out images.

    The candidates are refined alike (the intrinsics as in ``full``, the solve without
    correction of the chosen intrinsics model, ``refine_intrinsics`` free; the noise levels
    fixed at ``full``'s), but for the kinematic parameters; a held-out image is predicted
    through its joint angles with the fold's parameters (its pose corrected by ``J_i p``).
    Unless ``exact``, the folds are approximated by one Gauss-Newton step from ``full``
    (:func:`~handeye_cli.core.refine.leave_out_prediction`); when that leaves a comparison
    of the rule in doubt (:func:`_verdict`), every candidate's folds are solved.

    The rule (:func:`decide_kinematics`), stricter than the intrinsics': the candidates are
    taken simplest first (no correction, then ``kinds`` in order); a correction must beat no
    correction as another model beats the camera file (held-out RMS lower by more than
    :data:`TOLERANCE`, and better in more images than chance allows: sign test p below
    :data:`SIGNIFICANCE`), and replaces a simpler correction chosen so far when its held-out
    RMS is lower by more than :data:`TOLERANCE` (:func:`decide_kinematics`). A tie goes to
    the simpler; a session whose robot model is exact keeps no correction unless its noise
    fakes a significant gain. Where no correction is the closed form (``unrefined_method``), a
    correction must also beat the same refinement without it (:data:`REFINED_NO_CORRECTION`,
    never chosen): the gain must be the correction's, not the refinement's.

    Parameters
    ----------
    obs : the images the solve keeps; at most :data:`MAX_IMAGES` of them are compared.
    full : the solve without correction on all of ``obs`` (its robot corrections of every image).
    refine_intrinsics : the intrinsics the chosen model refines (False: held at ``full.camera``).
    intrinsics : what they are, for the user.
    kinds : the corrections to compare (``solve.KINEMATICS``), simplest first.
    terms : the Jacobians and priors of a kind on observations (:data:`KinematicTerms`).
    unrefined_method : when the intrinsics choice kept the closed form unrefined, its method:
        no correction is then that closed form (its folds solved, :func:`closed_form_errors`),
        and the corrections are refined from ``full``, the default's refinement.
    """
    start = time.perf_counter()
    n = len(obs.images)
    idx = distinct_sorted(np.linspace(0, n - 1, min(n, MAX_IMAGES)).astype(int))
    sub = subset_observations(obs, idx)
    k = min(folds, len(sub.images))
    compared = [NO_CORRECTION, *([REFINED_NO_CORRECTION] if unrefined_method else []), *kinds]
    kin_terms: dict[str, tuple[np.ndarray, np.ndarray] | None] = {NO_CORRECTION: None, REFINED_NO_CORRECTION: None}
    kin_terms.update({kind: terms(sub, kind) for kind in kinds})
    count = np.array([float(len(d.corner_ids)) for d in sub.detections])
    errors: dict[str, tuple[np.ndarray, np.ndarray] | str] = {}
    approximate: list[str] = []
    redo = True
    if not exact:
        problem, pixel_sigma = refine_problem(sub, full.camera)
        settings = RefineSettings(pixel_sigma, full.robot_sigma_mm * 1e-3, float(np.deg2rad(full.robot_sigma_deg)))
        corrections = None if full.robot_corrections is None else full.robot_corrections[idx]
        plain = CandidateModel(refine_intrinsics, full.camera.camera_matrix, full.camera.dist_coeffs)
        for kind in kinds:
            jac, sigma = kin_terms[kind]  # type: ignore[misc]
            models = {kind: replace(plain, kinematics=True)}
            plain_name = REFINED_NO_CORRECTION if unrefined_method else NO_CORRECTION
            if plain_name not in errors:
                models[plain_name] = plain
            got = leave_out_prediction(replace(problem, kinematic_jacobians=jac, kinematic_prior_sigma=sigma),
                                       full.transform, full.target, settings, folds_of(len(sub.images), k), models,
                                       corrections)
            for model, sq in got.items():
                if sq is not None:
                    errors[model] = (sq, count)
                    approximate.append(model)
        if unrefined_method is not None:
            errors[NO_CORRECTION] = _unrefined_errors(sub, k, unrefined_method, count)
        rms, per_image, _ = _figures(errors)
        redo = any(m not in errors for m in compared) or _kinematic_doubts(rms, per_image, compared)
    if redo:
        errors, approximate = {}, []
        for model in compared:
            if model == NO_CORRECTION and unrefined_method is not None:
                errors[model] = _unrefined_errors(sub, k, unrefined_method, count)
                continue
            try:
                errors[model] = (kinematic_held_out_errors(sub, full, refine_intrinsics, k, kin_terms[model], idx),
                                 count)
            except (SolveError, np.linalg.LinAlgError) as err:
                errors[model] = str(err) or "a fold's normal equations are singular"
    rms, per_image, unusable = _figures(errors)
    return KinematicChoice(decide_kinematics(rms, per_image, compared), compared,
                           {m: rms[m] for m in compared if m in rms}, intrinsics, k, len(sub.images),
                           time.perf_counter() - start, [m for m in compared if m in approximate],
                           {m: unusable[m] for m in compared if m in unusable})


def _unrefined_errors(obs: Observations, folds: int, method: str,
                      count: np.ndarray) -> tuple[np.ndarray, np.ndarray] | str:
    """:func:`closed_form_errors` with the corner counts, or why a fold could not be solved."""
    try:
        return closed_form_errors(obs, folds, method), count
    except SolveError as err:  # a fold's motions do not determine the transform
        return str(err)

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

``--fixed-intrinsics``, ``--refine-intrinsics``, ``--no-refine`` and ``--method`` choose
the model explicitly and skip the comparison.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np

from handeye_cli.core.errors import SolveError
from handeye_cli.core.model import MIN_POSES, CalibrationResult, Observations
from handeye_cli.pipeline.figures import format_figure
from handeye_cli.pipeline.observe import subset_observations
from handeye_cli.pipeline.predict import check_images

#: A solver: :func:`handeye_cli.pipeline.solve.solve_observations` (passed in, since the
#: solve calls this module).
Solver = Callable[[Observations, object], CalibrationResult]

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
#: The comparison looks at most at this many images (evenly spread over the session),
#: so that its cost stays bounded on large sessions.
MAX_IMAGES = 30
#: A camera file without a lens model is pointed out when refining the distortion
#: predicts held-out images this many times better than the file.
UNMODELLED_LENS_FACTOR = 1.3


@dataclass(frozen=True)
class ModelChoice:
    """The held-out comparison of the candidate models.

    Attributes
    ----------
    chosen : the model used (a key of :data:`MODELS`).
    held_out_rms_px : model -> RMS over every corner of the held-out images, pixels
        (``inf`` where a fold could not be solved).
    folds, images : how the comparison was made.
    seconds : what it cost.
    warnings : what the user should know.
    unusable : model -> why it could not be compared (a fold could not be solved, or
        its intrinsics give an image no board pose); such a model is never chosen.
    """

    chosen: str
    held_out_rms_px: dict[str, float]
    folds: int
    images: int
    seconds: float
    warnings: list[str] = field(default_factory=list)
    unusable: dict[str, str] = field(default_factory=dict)

    def note(self) -> str:
        """One line for the user: what was chosen and what each model predicted."""
        ranked = sorted(((m, v) for m, v in self.held_out_rms_px.items() if m not in self.unusable),
                        key=lambda kv: kv[1])
        figures = "; ".join(f"{MODEL_TEXT[m]} {format_figure(v)} px" for m, v in ranked)
        dropped = "".join(f"; not usable: {MODEL_TEXT[m]} ({why})" for m, why in self.unusable.items())
        return (
            f"model chosen by held-out prediction ({self.folds}-fold over {self.images} images, "
            f"{self.seconds:.1f} s): {MODEL_TEXT[self.chosen]}; held-out RMS: {figures or 'none'}{dropped}"
        )

    def as_mapping(self) -> dict[str, object]:
        return {
            "chosen": self.chosen,
            "folds": self.folds,
            "images": self.images,
            "held_out_rms_px": {m: (None if not np.isfinite(v) else round(float(v), 6))
                                for m, v in self.held_out_rms_px.items()},
        }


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
    obs: Observations, options: object, folds: int, solve: Solver
) -> tuple[np.ndarray, np.ndarray]:
    """Per image, the summed squared corner error (px^2) and the corner count, as predicted
    by the solve of the fold that did not see it."""
    n = len(obs.images)
    sq, count = np.zeros(n), np.zeros(n)
    for f in range(folds):
        test = [k for k in range(n) if k % folds == f]
        train = [k for k in range(n) if k % folds != f]
        sol = solve(subset_observations(obs, train), options)
        held = subset_observations(obs, test)
        if sol.camera is not obs.camera:
            held = replace(held, camera=sol.camera)
        for k, check in zip(test, check_images(held, sol.transform, sol.target)):
            sq[k], count[k] = float(np.sum(check.errors_px**2)), len(check.errors_px)
    return sq, count


def choose_model(obs: Observations, options: object, solve: Solver, folds: int = FOLDS) -> ModelChoice:
    """Compare the candidate models on held-out images; see the module docstring.

    ``obs`` are the images the solve keeps (after the bad-pose search); the comparison's
    fold solves skip that search and the convention checks, and fix the robot noise
    levels to those the default finds on the compared images, so that only the model
    differs (and no fold repeats the noise estimation).
    """
    start = time.perf_counter()
    n = len(obs.images)
    idx = np.unique(np.linspace(0, n - 1, min(n, MAX_IMAGES)).astype(int))
    sub = subset_observations(obs, idx)
    k = min(folds, len(sub.images))
    base = replace(options, keep_all=True, check_conventions=False)  # type: ignore[type-var]
    # The noise levels the default finds on these images are fixed in every fold solve:
    # only the model differs between candidates, and no fold repeats the estimation.
    default = solve(sub, options_for("file", base))
    if default.refinement:
        base = replace(base, robot_sigma_mm=float(default.refinement["robot_sigma_mm"]),
                       robot_sigma_deg=float(default.refinement["robot_sigma_deg"]))
    # without a focal refinement on these images the focal check is the camera file as is
    same_as_fixed = "focal refined" not in default.camera.source
    rms: dict[str, float] = {}
    per_image: dict[str, np.ndarray] = {}
    unusable: dict[str, str] = {}
    for model in MODELS:
        if model == "fixed" and same_as_fixed and "file" in per_image:
            rms[model], per_image[model] = rms["file"], per_image["file"]
            continue
        try:
            sq, count = held_out_errors(sub, options_for(model, base), k, solve)
        except SolveError as err:  # a fold not solved, or intrinsics that give an image no board pose
            rms[model], unusable[model] = float("inf"), str(err)
            continue
        with np.errstate(over="ignore", invalid="ignore"):
            rms[model] = float(np.sqrt(sq.sum() / count.sum()))
            mse = sq / count
        if not (np.isfinite(rms[model]) and np.all(np.isfinite(mse))):
            rms[model], unusable[model] = float("inf"), "its held-out prediction overflows"
            continue
        per_image[model] = mse
    chosen = "file"
    if "file" in per_image:
        for model, mse in per_image.items():
            better = rms[model] < rms["file"] * (1.0 - TOLERANCE) and sign_test_p(mse, per_image["file"]) < SIGNIFICANCE
            if better and rms[model] < rms[chosen]:
                chosen = model
    elif per_image:
        chosen = min(per_image, key=lambda m: rms[m])
    warnings = []
    dist = np.asarray(obs.camera.dist_coeffs, dtype=float)
    lens_better = {"lens", "file"} <= per_image.keys() and rms["lens"] * UNMODELLED_LENS_FACTOR < rms["file"]
    if not np.any(dist) and lens_better:
        warnings.append(
            f"the camera file has no lens distortion model, and the images show one: with the distortion refined "
            f"the solve predicts held-out images at {format_figure(rms['lens'], 2)} px against "
            f"{format_figure(rms['file'], 2)} px with the file as is; calibrate the camera (handeye intrinsics "
            "on a session of board images, or --refine-intrinsics)"
        )
    return ModelChoice(chosen, rms, k, len(sub.images), time.perf_counter() - start, warnings, unusable)

"""Joint-space simulated sessions: a UR5e whose true kinematics differ from its nominal model.

The session a digital twin of an uncalibrated arm records (a ROS URDF without the factory
calibration, issue 30): the camera sees the board from where the arm truly is, the true
forward kinematics of the joint angles, while ``robot.csv`` holds the joint angles and the
TCP poses the nominal model gives for them, as the controller would report.

How a session is drawn
----------------------
The rig is :func:`handeye_cli.pipeline.simulate.default_rig`'s, with the eye-in-hand
board nearer the base and the camera 0.35-0.6 m from it, so that most views
:func:`~handeye_cli.pipeline.simulate.sample_target2cam` draws are within the UR5e's
reach. For each view, the true ``gripper2base`` (the flange; no TCP offset) follows
from the rig's chain; its joint angles are found as a controller's inverse kinematics
finds them near a reference configuration (:data:`REFERENCE_Q_RAD`): the true model's
damped least squares (:func:`handeye_cli.core.kinematics.inverse_kinematics`) follows
the TCP from the reference's pose to the view's in :data:`IK_STEPS` steps. A view is
kept when that converges within the UR's joint range, on the reference's side of the
shoulder, elbow and wrist and clear of their singularities (:data:`MIN_SINE`); else
another is drawn. ``robot.csv`` then gets the nominal model's ``tcp2base(q)`` as its
pose columns and ``q`` as the capture's joint columns
(:data:`handeye_cli.io.poses.CAPTURE_JOINT_COLUMNS`), every number exact; the images
are rendered by ``handeye simulate``'s renderer (:func:`~handeye_cli.pipeline.simulate.write_session`).

``ground_truth.yaml`` holds what ``handeye simulate`` writes (the true ``transform``,
``target``, camera, ``gripper2base_true``) plus ``robot_model_true``, the preset and the
DH deltas of the arm (:func:`handeye_cli.io.robot_model.perturbed_arm_block`): a
session folder is a twin's rig as it stands (``handeye capture --camera sim:FOLDER``).
"""

from __future__ import annotations

import math
import os
from dataclasses import field, replace
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from handeye_cli.core.errors import UsageError
from handeye_cli.core.geometry import (
    invert_transform,
    rotation_from_rotvec,
    rotvec_from_rotation,
    transform_from_pose_rotvec,
    transform_from_rotation_translation,
)
from handeye_cli.core.kinematics import PerturbedArm, RobotModel, inverse_kinematics
from handeye_cli.core.records import record
from handeye_cli.io.robot_model import perturbed_arm_block
from handeye_cli.pipeline.simulate import (
    ImageQuality,
    RigSpec,
    SimulatedSession,
    SimulateOptions,
    check_out_dir,
    default_camera,
    default_rig,
    sample_target2cam,
    staged_folder,
    write_session,
)

Array = NDArray[np.float64]

#: The arm of every joint-space session: the nominal model its controller reports with.
ARM_PRESET = "ur5e"
#: The configurations the inverse kinematics starts from, radians: the UR5e's solution,
#: elbow up, for the view straight at the board's centre (eye-in-hand: the tool above the
#: board pointing down; eye-to-hand: the board held up to the camera).
REFERENCE_Q_RAD = {
    "eye-in-hand": (2.171, -1.306, 1.148, -1.459, -1.483, 2.143),
    "eye-to-hand": (-2.819, -1.531, 1.932, -1.408, 0.752, 0.856),
}
#: Steps from the reference's TCP pose to a view's, each solved from the one before.
IK_STEPS = 6
#: Iterations of each step (Newton's from the step before takes about 5 to 1e-11).
IK_ITERATIONS_PER_STEP = 30
#: A kept configuration has |sin| of the elbow angle (q3), of the wrist angle (q5) and the
#: wrist centre's distance from the base axis (metres) above this: clear of the elbow,
#: wrist and shoulder singularities, where a real controller slows down or stops.
MIN_SINE = 0.1
#: Every UR joint turns within +-2 pi.
UR_JOINT_LIMIT_RAD = 2.0 * math.pi
#: Views drawn per view kept before giving up (at most; the rigs keep about 2 of 3).
MAX_DRAWS_PER_VIEW = 20


def joint_rig(setup: str, image_size: tuple[int, int]) -> RigSpec:
    """The rig of a joint-space session: :func:`default_rig` within a UR5e's reach, no pose noise.

    Eye-in-hand the board lies at (0.30, -0.25) m on the table (as the planned-capture twin's),
    the camera 0.35-0.6 m from it; eye-to-hand as :func:`default_rig`. The reported poses
    have no noise of their own: they are the nominal model's poses of exact joint angles.
    """
    rig = default_rig(setup, camera=default_camera(image_size))
    if setup == "eye-in-hand":
        rig = replace(rig, target2world=transform_from_pose_rotvec([0.30, -0.25, 0.01, math.pi, 0.0, 0.1]),
                      distance_m=(0.35, 0.6))
    return replace(rig, robot_noise_mm=0.0, robot_noise_deg=0.0)


@record
class JointSessionOptions:
    """What :func:`simulate_joint_session` draws and renders, checked when made.

    Attributes
    ----------
    setup : ``"eye-in-hand"`` or ``"eye-to-hand"``.
    n_poses : views to render, at least 3.
    seed : seed of the views and the images (the arm is drawn by the caller), >= 0.
    image_size : (width, height) pixels.
    quality : the images' blur and sensor noise.

    Raises
    ------
    UsageError
        An option out of range, as :class:`~handeye_cli.pipeline.simulate.SimulateOptions` says.
    """

    setup: str = "eye-in-hand"
    n_poses: int = 35
    seed: int = 0
    image_size: tuple[int, int] = (1280, 960)
    quality: ImageQuality = field(default_factory=ImageQuality)

    def __post_init__(self) -> None:
        checked = SimulateOptions(setup=self.setup, n_poses=self.n_poses, seed=self.seed, image_size=self.image_size,
                                  quality=self.quality)
        object.__setattr__(self, "image_size", checked.image_size)


@record
class JointSimulatedSession:
    """What :func:`simulate_joint_poses` draws.

    Attributes
    ----------
    session : the views as :func:`~handeye_cli.pipeline.simulate.simulate_poses` gives them:
        ``target2cam`` (N, 4, 4) true board poses in the camera frame, ``gripper2base_true``
        (N, 4, 4) the true flange poses, ``gripper2base_reported`` (N, 4, 4) the nominal
        model's poses of the same joint angles (base frame, metres).
    q_rad : (N, 6) the joint angles, radians, base joint first.
    arm : the arm: its nominal model and true DH.
    """

    session: SimulatedSession
    q_rad: Array
    arm: PerturbedArm


def _interpolated(start: Array, end: Array, fraction: float) -> Array:
    """(4, 4) the pose ``fraction`` of the way from ``start`` to ``end`` (straight line, shortest turn)."""
    turn = rotvec_from_rotation(start[:3, :3].T @ end[:3, :3])
    return transform_from_rotation_translation(start[:3, :3] @ rotation_from_rotvec(fraction * turn),
                                               start[:3, 3] + fraction * (end[:3, 3] - start[:3, 3]))


def joint_angles_near(model: RobotModel, tcp2base: Array, reference_q_rad: Array) -> Array | None:
    """(6,) joint angles of ``model`` for ``tcp2base`` (4, 4) in the configuration of ``reference_q_rad``.

    The TCP is followed from the reference's pose in :data:`IK_STEPS` steps, each solved by
    :func:`~handeye_cli.core.kinematics.inverse_kinematics` from the step before. None when a
    step does not converge, or the answer leaves the joint range, turns the shoulder, elbow or
    wrist to the other side from the reference, or lies within :data:`MIN_SINE` of a singularity.
    """
    start = model.tcp2base(reference_q_rad)
    q: Array | None = np.asarray(reference_q_rad, dtype=float)
    for step in range(1, IK_STEPS + 1):
        assert q is not None
        q = inverse_kinematics(model, _interpolated(start, tcp2base, step / IK_STEPS), q,
                               max_iterations=IK_ITERATIONS_PER_STEP)
        if q is None:
            return None
    assert q is not None
    elbow, wrist = np.sin(q[2]), np.sin(q[4])
    ref_elbow, ref_wrist = np.sin(reference_q_rad[2]), np.sin(reference_q_rad[4])
    _, after = model.chain.joint_frames(q)
    wrist_centre = after[0, 4, :3, 3]  # the origin of frame 5: on the axes of joints 5 and 6
    if (abs(elbow) < MIN_SINE or abs(wrist) < MIN_SINE or elbow * ref_elbow < 0 or wrist * ref_wrist < 0
            or math.hypot(wrist_centre[0], wrist_centre[1]) < MIN_SINE or np.any(np.abs(q) > UR_JOINT_LIMIT_RAD)):
        return None
    return q


def simulate_joint_poses(rig: RigSpec, arm: PerturbedArm, n_poses: int,
                         rng: np.random.Generator) -> JointSimulatedSession:
    """Draw ``n_poses`` views of ``rig`` that ``arm`` reaches, with their joint angles (module docstring).

    Raises
    ------
    UsageError
        Fewer than ``n_poses`` views reachable within :data:`MAX_DRAWS_PER_VIEW` draws each.
    """
    reference = np.array(REFERENCE_Q_RAD[rig.setup])
    true_model = arm.true
    target2cam: list[Array] = []
    gripper2base: list[Array] = []
    joints: list[Array] = []
    for _ in range(MAX_DRAWS_PER_VIEW * n_poses):
        if len(joints) == n_poses:
            break
        t2c = sample_target2cam(rig, rng)
        if rig.setup == "eye-in-hand":  # target2base = gripper2base @ cam2gripper @ target2cam
            g2b = rig.target2world @ invert_transform(rig.cam2hand @ t2c)
        else:  # target2gripper = base2gripper @ cam2base @ target2cam
            g2b = invert_transform(rig.target2world @ invert_transform(rig.cam2hand @ t2c))
        q = joint_angles_near(true_model, g2b, reference)
        if q is None:
            continue
        joints.append(q)
        gripper2base.append(true_model.tcp2base(q))  # within 1e-11 of g2b: the truth the images are rendered from
        hand2cam = invert_transform(rig.cam2hand)
        if rig.setup == "eye-in-hand":
            target2cam.append(hand2cam @ invert_transform(gripper2base[-1]) @ rig.target2world)
        else:
            target2cam.append(hand2cam @ gripper2base[-1] @ rig.target2world)
    if len(joints) < n_poses:
        raise UsageError(f"only {len(joints)} of {n_poses} views of the board are within the {ARM_PRESET}'s reach "
                         f"after {MAX_DRAWS_PER_VIEW * n_poses} draws: ask for fewer poses")
    q_rad = np.array(joints)
    session = SimulatedSession(rig, np.array(target2cam), np.array(gripper2base), arm.nominal.tcp2base(q_rad))
    return JointSimulatedSession(session, q_rad, arm)


def write_joint_session(out_dir: str | os.PathLike[str], sim: JointSimulatedSession, seed: int,
                        jobs: int | None = None, quality: ImageQuality | None = None) -> Path:
    """Render the images and write the session folder (module docstring) into ``out_dir``."""
    return write_session(out_dir, sim.session, seed, jobs=jobs, quality=quality or ImageQuality(),
                         joints_rad=sim.q_rad, truth_extra={"robot_model_true": perturbed_arm_block(sim.arm)})


def simulate_joint_session(out_dir: str | os.PathLike[str], options: JointSessionOptions, arm: PerturbedArm,
                           jobs: int | None = None) -> JointSimulatedSession:
    """Simulate a joint-space session of ``arm`` into ``out_dir`` (a new or empty folder); return what was drawn.

    As :func:`~handeye_cli.pipeline.simulate.simulate_session`: checked before anything is
    written, rendered into a temporary folder that becomes ``out_dir`` at the end.

    Raises
    ------
    UsageError
        ``out_dir`` is a file or a folder that is not empty, or cannot be written; too few
        views within the arm's reach.
    """
    out = Path(out_dir)
    check_out_dir(out)
    rig = joint_rig(options.setup, options.image_size)
    sim = simulate_joint_poses(rig, arm, options.n_poses, np.random.default_rng(options.seed))
    with staged_folder(out) as staging:
        write_joint_session(staging, sim, options.seed, jobs=jobs, quality=options.quality)
    return sim


__all__ = [
    "ARM_PRESET",
    "REFERENCE_Q_RAD",
    "JointSessionOptions",
    "JointSimulatedSession",
    "joint_angles_near",
    "joint_rig",
    "simulate_joint_poses",
    "simulate_joint_session",
    "write_joint_session",
]

"""A command loads what it uses, and importing a module does no work.

``handeye solve`` of a session folder reads images, a pose file, a board and a camera
file: the ROS bag reader, the URDF reader, the session writer of ``handeye capture``, the
method comparison, the camera calibration, the other target types, the capture, plan and
report layers are not loaded for it (each is imported where it is used), and its help
loads neither PyYAML nor a bag module. Importing :mod:`handeye_cli.core.kinematics` builds
no robot model: a preset is built, and its chain checked, when it is first looked up. Each
check runs in a fresh interpreter, since this one has imported everything already.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from tests.test_layers import _loaded_after

#: Modules a solve of a session folder with a camera file never uses (nor their packages' other modules).
NOT_USED_BY_A_FOLDER_SOLVE = (
    "rosbags",
    "xml.parsers.expat",  # the URDF reader's
    "handeye_cli.io.robot_model",
    "handeye_cli.io.session_writer",
    "handeye_cli.core.coverage",
    "handeye_cli.pipeline.compare",
    "handeye_cli.vision.intrinsics",
    "handeye_cli.pipeline.simulate",
    "handeye_cli.pipeline.plan",
    "handeye_cli.core.plan",
    "handeye_cli.io.export",
    # not a bag: the bag reader is not loaded (only io/bag_paths, whose is_bag says it is not one, and
    # pipeline/bag_options, the bag options' defaults)
    "handeye_cli.pipeline.bags",
    "handeye_cli.io.bags",
    # no robot model: the kinematics are not loaded (a pose file of TCP poses), and a pose file
    # with one row per image is matched to the images by name, not by time
    "handeye_cli.core.timesync",
    "handeye_cli.core.kinematics",
    # the detection's threads are core/threads' (concurrent.futures loads logging), and a file is
    # written through a temporary name of io/atomic's own (tempfile loads shutil, bz2, lzma)
    "concurrent.futures",
    "logging",
    "tempfile",
    "shutil",
    # the solve's random draws: the bad-pose search's are Python's (fewer than 64 images)
    "numpy.random",
    # medians and set operations through core/numeric (numpy's check for masked arrays)
    "numpy.ma",
    # the session's board is a ChArUco board: the other target types' modules are not loaded, nor
    # the corner-order flips of grid boards
    "handeye_cli.core.flips",
    "handeye_cli.vision.targets.chessboard",
    "handeye_cli.vision.targets.circles",
    "handeye_cli.vision.targets.aprilgrid",
)
#: Packages none of whose modules a solve of a session folder uses.
PACKAGES_NOT_USED = ("handeye_cli.capture", "handeye_cli.report")


def test_a_folder_solve_loads_no_bag_urdf_capture_or_plan_module(eye_in_hand_session, tmp_path):
    out = tmp_path / "handeye.yaml"
    loaded = _loaded_after(
        "from handeye_cli.app.cli import main\n"
        f"try:\n    main(['solve', {str(eye_in_hand_session)!r}, '--output', {str(out)!r}, '--jobs', '1'])\n"
        "except SystemExit as done:\n    assert done.code == 0, done.code"
    )
    assert out.is_file()  # the solve ran to its end
    for used in ("handeye_cli.pipeline.session_input", "handeye_cli.pipeline.solve", "handeye_cli.io.result_file",
                 "cv2", "yaml"):
        assert used in loaded
    assert [m for m in NOT_USED_BY_A_FOLDER_SOLVE if m in loaded] == []
    assert [m for m in sorted(loaded) if m.startswith(PACKAGES_NOT_USED)] == []


#: The functions of core/kinematics.py that build a model, check its chain or move it: none runs at import.
BUILDS_A_MODEL = ("_ur_preset", "from_dh", "chain", "_check_origin", "check_model", "joint_frames", "flange2base",
                  "tcp2base")

_COUNT_KINEMATICS_CALLS = """
import json, sys
calls = []
def profile(frame, event, arg):
    if event == "call" and frame.f_code.co_filename.endswith("core/kinematics.py"):
        calls.append(frame.f_code.co_name)
sys.setprofile(profile)
from handeye_cli.core.kinematics import PRESETS
names = list(PRESETS)
asked = ("ur5e" in PRESETS, "ur6" in PRESETS, len(PRESETS))
at_import = list(calls)
first = PRESETS["ur5e"]
same = PRESETS["ur5e"] is first and PRESETS.get("ur5e") is first
sys.setprofile(None)
print(json.dumps({"at_import": at_import, "names": names, "asked": asked, "after_lookup": calls[len(at_import):],
                  "same": same, "name": first.name}))
"""


def test_importing_kinematics_builds_no_preset_until_one_is_looked_up():
    run = subprocess.run([sys.executable, "-c", _COUNT_KINEMATICS_CALLS], capture_output=True, text=True, check=True,
                         cwd=Path(__file__).resolve().parent.parent)
    seen = json.loads(run.stdout)
    assert [c for c in seen["at_import"] if c in BUILDS_A_MODEL] == []
    # the names, ``in`` and ``len`` are there without a model
    assert seen["names"] == ["ur3", "ur5", "ur10", "ur3e", "ur5e", "ur10e", "ur16e"]
    assert seen["asked"] == [True, False, 7]
    # the first look-up builds that model (and checks its chain); later ones return the same object
    assert {"_ur_preset", "from_dh", "chain", "_check_origin"} <= set(seen["after_lookup"])
    assert seen["same"] is True
    assert seen["name"] == "UR5e (nominal DH)"


def test_the_help_of_solve_and_verify_loads_no_yaml_and_no_bag_module():
    for command in ("solve", "verify"):
        loaded = _loaded_after(
            "from handeye_cli.app.cli import main\n"
            f"try:\n    main([{command!r}, '--help'])\nexcept SystemExit:\n    pass"
        )
        assert f"handeye_cli.app.{command}" in loaded
        assert [m for m in ("yaml", "handeye_cli.pipeline.bags", "handeye_cli.io.bags") if m in loaded] == [], command

"""core/model.py: the names of the answer and of the board pose, and the frames they map into."""

from __future__ import annotations

import pytest

from handeye_cli.core.model import TARGET_NAMES, TRANSFORM_NAMES, destination_frame


def test_each_setups_transforms_map_into_the_frames_docs_conventions_names():
    assert {setup: destination_frame(name) for setup, name in TRANSFORM_NAMES.items()} == {
        "eye-in-hand": "gripper", "eye-to-hand": "base"}
    assert {setup: destination_frame(name) for setup, name in TARGET_NAMES.items()} == {
        "eye-in-hand": "base", "eye-to-hand": "gripper"}
    assert destination_frame("tcp2base") == "base"


@pytest.mark.parametrize("name", ["cam", "2base", "cam2", "cam2grip2base", ""])
def test_a_name_that_is_not_source2destination_is_refused(name):
    with pytest.raises(ValueError, match="not a transform name"):
        destination_frame(name)

"""The shipped sample session: the quick start's result lands on the truth."""

from pathlib import Path

import numpy as np
import yaml
from click.testing import CliRunner

from handeye_cli.app.cli import main
from handeye_cli.core.geometry import transform_difference

SAMPLE = Path(__file__).resolve().parent.parent / "calib_data"


def test_quick_start_result_is_within_half_a_millimetre_of_the_truth(tmp_path):
    out = tmp_path / "handeye.yaml"
    res = CliRunner().invoke(main, ["solve", str(SAMPLE), "-o", str(out)])
    assert res.exit_code == 0, res.stderr
    result = yaml.safe_load(out.read_text())
    truth = yaml.safe_load((SAMPLE / "ground_truth.yaml").read_text())
    dt, dr = transform_difference(np.array(result["transform"]["matrix"]), np.array(truth["transform"]["matrix"]))
    # measured 0.126 mm / 0.006 deg; the camera file holds the true intrinsics, so the
    # focal check must leave them alone (it once refined them here, to 0.37 mm)
    assert dt * 1000 < 0.2 and np.rad2deg(dr) < 0.02, (dt * 1000, np.rad2deg(dr))
    assert len(result["images"]["used"]) == 20
    assert result["camera"]["source"] == "file"
    assert not any("focal length" in w for w in result.get("warnings", []))
    assert "focal length: kept from the camera file" in res.output
    assert 0 <= result["refinement"]["focal_check_percent"] < 0.05

import json
import subprocess
import sys

import numpy as np
import pytest
from numpy.testing import assert_allclose

from schedopt.cli import commands, main

from conftest import PROBLEMS, ROOT

PAPER = str(PROBLEMS / "paper_two_position.toml")


def _run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_help_lists_commands(capsys):
    with pytest.raises(SystemExit) as e:
        main(["--help"])
    assert e.value.code == 0
    out = capsys.readouterr().out
    for c in ("check", "drift"):
        assert c in out
    assert commands()[:2] == ["check", "drift"]


def test_check_prints_units(capsys):
    code, out, _ = _run(capsys, "check", PAPER)
    assert code == 0
    assert "latitude_deg" in out and "[deg]" in out and "[deg/h]" in out


def test_check_json(capsys):
    code, out, _ = _run(capsys, "check", PAPER, "--json")
    data = json.loads(out)
    assert code == 0 and data["valid"] is True
    assert_allclose(data["problem"]["site"]["latitude_deg"], 34.2, rtol=1e-12)


def test_drift_issue_example_cancels(capsys):
    code, out, _ = _run(capsys, "drift", PAPER, "--angles", "0,180", "--dwells", "120,120",
                        "--ideal-rotations", "--json")
    assert code == 0
    d = json.loads(out)
    m = np.array(d["drift_integral_matrix_s"])
    assert d["total_s"] == 240.0
    assert_allclose(m[:2, :2], 0.0, atol=1e-9 * d["total_s"])
    assert 0 <= d["horizontal_drift_residual"] < 0.01  # only the tilt-projected eps_z is left

    code, out, _ = _run(capsys, "drift", PAPER, "--angles", "0,90", "--dwells", "120,120",
                        "--ideal-rotations", "--json")
    m = np.array(json.loads(out)["drift_integral_matrix_s"])
    assert np.abs(m[:2, :2]).max() > 100.0


def test_drift_reference_plan_with_real_rotations(capsys):
    code, out, _ = _run(capsys, "drift", PAPER, "--json")
    d = json.loads(out)
    assert code == 0
    assert_allclose(d["total_s"], 240.0, rtol=1e-12)
    assert_allclose(d["rotation_s"], 7.0, rtol=1e-12)  # 180 deg at 30 deg/s, 30 deg/s^2
    # The rotation's own drift integral spoils the perfect cancellation slightly.
    assert 1e-3 < d["horizontal_drift_residual"] < 0.05


def test_drift_human_output(capsys):
    code, out, _ = _run(capsys, "drift", PAPER)
    assert code == 0 and "horizontal drift residual" in out


def test_drift_schedule_file_round_trip(capsys, tmp_path):
    code, out, _ = _run(capsys, "drift", PAPER, "--angles", "0,120,240", "--dwells", "70,70,70", "--json")
    f = tmp_path / "s.json"
    f.write_text(json.dumps(json.loads(out)["schedule"]))
    code2, out2, _ = _run(capsys, "drift", PAPER, "--schedule", str(f), "--json")
    assert code2 == 0
    assert json.loads(out2)["drift_integral_matrix_s"] == json.loads(out)["drift_integral_matrix_s"]


@pytest.mark.parametrize("argv,needle", [
    (["drift", "nope.toml"], "nope.toml"),
    (["drift", PAPER, "--angles", "0,1x0", "--dwells", "1,1"], "--angles"),
    (["drift", PAPER, "--angles", "0,180", "--dwells", "120"], "--dwells"),
    (["drift", PAPER, "--angles", "0,180", "--dwells", "120,120", "--axes", "z,x"], "axis"),
])
def test_bad_input_exit_2(capsys, argv, needle):
    code, out, err = _run(capsys, *argv)
    assert code == 2
    assert needle in err and "Traceback" not in err
    assert out == ""


def test_console_script_bad_problem_exit_2(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[site]\nlatitude_deg = 91\n[imu.gyro]\nbias_dph = 0.01\n[imu.accel]\nbias_ug = 50\n")
    r = subprocess.run([sys.executable, "-m", "schedopt", "check", str(bad)], capture_output=True, text=True,
                       cwd=ROOT)
    assert r.returncode == 2
    assert "bad.toml" in r.stderr and "site.latitude_deg" in r.stderr and "Traceback" not in r.stderr

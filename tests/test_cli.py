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


# ---- robustness of the command line ------------------------------------------------

def test_a_schedule_may_start_with_a_negative_angle(capsys):
    code, out, _ = _run(capsys, "drift", PAPER, "--angles", "-90,90", "--dwells", "100,100", "--ideal-rotations",
                        "--json")
    assert code == 0
    d = json.loads(out)
    assert [p["angle_deg"] for p in d["schedule"]["positions"]] == [-90.0, 90.0]
    # A negative dwell is now refused for its sign, not as an unparsable option.
    code, _, err = _run(capsys, "drift", PAPER, "--angles", "-90,90", "--dwells", "-5,245")
    assert code == 2 and "--dwells" in err and "> 0" in err


@pytest.mark.parametrize("argv,kind", [
    (["design", PAPER, "--out", "{file}"], "not a folder"),
    (["simulate", PAPER, "--runs", "2", "--out", "{dir}"], "is a folder"),
    (["design", PAPER, "--out", "{locked}/sub"], "permission denied"),
    (["report", PAPER, "--no-design", "--no-simulate", "--out", "{file}"], "not a folder"),
    (["study", str(ROOT / "studies" / "alignment_time_positions.toml"), "--out", "{file}"], "not a folder"),
])
def test_output_paths_are_checked_before_any_work(capsys, tmp_path, argv, kind):
    import os
    f = tmp_path / "a_file"
    f.write_text("x")
    d = tmp_path / "a_dir"
    d.mkdir()
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    if kind == "permission denied" and os.access(locked, os.W_OK):
        pytest.skip("running as a user who can write anywhere (root)")
    args = [a.format(file=f, dir=d, locked=locked) for a in argv]
    import time
    t0 = time.perf_counter()
    code, out, err = _run(capsys, *args)
    assert code == 2 and "--out" in err and kind in err, err
    assert "Traceback" not in err
    # Refused at once: no design or simulation ran first.
    assert time.perf_counter() - t0 < 5.0


def test_json_error_object_on_bad_input(capsys, tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text((PROBLEMS / "paper_two_position.toml").read_text().replace("arw_dpsh = 0.0005", "arw_dpsh = 1e6"))
    code, out, err = _run(capsys, "check", str(bad), "--json")
    assert code == 2
    d = json.loads(out)
    assert d["valid"] is False and d["error"]["key"] == "imu.gyro.arw_dpsh" and d["error"]["file"] == str(bad)
    assert "0 to 10" in d["error"]["allowed"]
    code, out, _ = _run(capsys, "drift", str(bad), "--json")
    assert code == 2 and json.loads(out)["error"]["key"] == "imu.gyro.arw_dpsh"


def test_huge_jobs_are_refused_unless_forced(capsys, tmp_path):
    study = tmp_path / "huge.toml"
    study.write_text(f'[study]\nbase = "{PAPER}"\n[sweep]\n"site.latitude_deg" = {{start = 0, stop = 60, num = 150}}\n'
                     '"alignment.fine_s" = {start = 60, stop = 600, num = 150}\n'
                     '"imu.gyro.bias_dph" = {start = 0.001, stop = 0.1, num = 150}\n')
    code, _, err = _run(capsys, "study", str(study), "--out", str(tmp_path / "out"))
    assert code == 2 and "refused" in err and "--force" in err and "days" in err
    assert not (tmp_path / "out").exists()
    code, _, err = _run(capsys, "simulate", PAPER, "--runs", "10000000")
    assert code == 2 and "refused" in err and "--force" in err
    dual = PROBLEMS / "three_position_dual_axis.toml"
    code, _, err = _run(capsys, "design", str(dual), "--positions", "32")
    assert code == 2 and "axis sequences" in err


def test_dry_run_streams_a_huge_study():
    # 3.4 million points: the first lines come at once and memory stays flat.
    import os
    import time
    study_text = (f'[study]\nbase = "{PAPER}"\n[sweep]\n"site.latitude_deg" = {{start = 0, stop = 60, num = 150}}\n'
                  '"alignment.fine_s" = {start = 60, stop = 600, num = 150}\n'
                  '"imu.gyro.bias_dph" = {start = 0.001, stop = 0.1, num = 150}\n')
    import tempfile
    with tempfile.TemporaryDirectory() as td:
        path = os.path.join(td, "huge.toml")
        with open(path, "w") as fh:
            fh.write(study_text)
        t0 = time.perf_counter()
        proc = subprocess.Popen([sys.executable, "-m", "schedopt", "study", path, "--dry-run"], stdout=subprocess.PIPE,
                                text=True, cwd=str(ROOT))
        lines = [proc.stdout.readline() for _ in range(50)]
        first = time.perf_counter() - t0
        proc.kill()
        proc.wait()
    assert "3375000 points" in lines[0]
    assert lines[-1].strip().startswith("48 ")
    assert first < 30.0


@pytest.mark.parametrize("argv", [
    ["design", PAPER, "--starts", "2"],
    ["simulate", PAPER, "--runs", "2", "--no-progress"],
    ["compare", PAPER],
    ["observability", PAPER],
])
def test_predictions_of_the_paper_problem_name_its_assumed_values(capsys, argv):
    """The paper gives no noise densities: every command that shows a prediction says which
    values were assumed, in the text and as the JSON key ``assumed``."""
    code, out, _ = _run(capsys, *argv)
    assert code == 0
    assert "assumed, not given by the source" in out and "imu.gyro.arw_dpsh = 0.0005 deg/sqrt(h)" in out
    code, out, _ = _run(capsys, *argv, "--json")
    assert code == 0
    keys = [a["key"] for a in json.loads(out)["assumed"]]
    assert "imu.gyro.arw_dpsh" in keys and "imu.gyro.bias_dph" not in keys

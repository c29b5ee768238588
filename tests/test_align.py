"""Alignment of recorded IMU data: PSINS's recordings, the round trip through files, bad data."""

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from conftest import PROBLEMS, ROOT
from schedopt import units
from schedopt.align import align
from schedopt.cli import main
from schedopt.figures import plot_alignment, text_overlaps
from schedopt.problem import load_problem, reference_schedule
from schedopt.recording import Recording, read, write
from schedopt.recording.description import schedopt_layout
from schedopt.sim.recorder import record

PSINS = ROOT / "tests" / "data" / "psins"
ALIGNVN = PSINS / "alignvn.toml"
PAPER = PROBLEMS / "paper_two_position.toml"
EXT = {"csv": ".csv", "npz": ".npz", "hdf5": ".h5", "psins-mat": ".mat"}


def _run(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


# -- PSINS's recordings (an independent tool made the data and aligned it) ---------------

@pytest.fixture(scope="module", params=["d1_single", "d2_two_position"])
def psins(request):
    path = PSINS / f"{request.param}.mat"
    if not path.exists():
        pytest.skip(f"{path} is absent")
    return path, align(path, load_problem(ALIGNVN))


def test_psins_heading_error_within_three_sigma(psins):
    _, res = psins
    err = res.truth["error"]
    assert np.all(np.abs(err) <= 3.0 * res.sigma), (err / units.ARCSEC, res.sigma / units.ARCSEC)


def test_psins_sigma_within_15_percent_of_psins(psins):
    _, res = psins
    ratio = res.phi_sigma / res.reference["sigma"]
    # alignvn's own 1-sigma of phi east, north, up with its settings, against this filter's.
    assert np.all(np.abs(ratio - 1.0) <= 0.15), ratio
    assert abs(res.sigma[2] / res.reference["sigma"][2] - 1.0) <= 0.15


def test_psins_heading_within_half_sigma_of_psins(psins):
    _, res = psins
    assert abs(res.reference["difference"][2]) <= 0.5 * res.sigma[2], res.reference["difference"] / units.ARCSEC


def test_psins_detected_schedule_is_the_truth(psins):
    path, res = psins
    import scipy.io
    t = scipy.io.loadmat(path, squeeze_me=True, struct_as_record=False)["truth"]
    angles = np.atleast_1d(t.index_angles_deg)
    dwells = np.atleast_1d(t.dwells_s)
    det = res.detected
    assert len(det.positions) == len(angles)
    assert np.all(np.abs(det.angles / units.DEG - angles) <= 0.5)
    assert np.all(np.abs(det.dwells - dwells) <= 0.5), det.dwells
    assert res.schedule_source == "detected" and abs(res.lead_in - float(t.static_leadin_s)) < 1e-9
    assert len(det.transitions) == len(angles) - 1
    for tr in det.transitions:
        assert abs(tr.duration - float(t.turn_s)) <= 0.5 + 0.1 * float(t.turn_s)


def test_psins_filter_sigma_is_the_designers_prediction(psins):
    _, res = psins
    # The filter on the recording and the analysis core on the detected schedule agree.
    np.testing.assert_allclose(res.body_sigma, res.linear_prediction, rtol=1e-4)


def test_psins_cli_json_keys_and_outputs(capsys, tmp_path):
    path = PSINS / "d2_two_position.mat"
    if not path.exists():
        pytest.skip(f"{path} is absent")
    out_dir = tmp_path / "out"
    code, out, _ = _run(capsys, "align", path, "--problem", ALIGNVN, "--json", "--out", out_dir, "--no-progress")
    assert code == 0
    d = json.loads(out)
    assert set(d["attitude_deg"]) == set(d["sigma_arcsec"]) == {"pitch", "roll", "heading"}
    assert [set(p) >= {"axis", "angle_deg", "dwell_s"} for p in d["detected_schedule"]["positions"]] == [True] * 2
    assert len(d["detected_schedule"]["transitions"]) == 1
    assert d["samples"] == 30000 and d["sample_rate_hz"] == pytest.approx(100.0) and d["wall_s"] > 0
    assert sorted(p.name for p in out_dir.iterdir()) == ["align.json", "alignment.png"]
    assert json.loads((out_dir / "align.json").read_text())["attitude_deg"] == d["attitude_deg"]
    code, text, _ = _run(capsys, "align", path, "--problem", ALIGNVN, "--no-progress")
    assert code == 0 and "heading" in text and "difference from the file's reference result" in text


def test_alignment_figure_is_legible():
    path = PSINS / "d2_two_position.mat"
    if not path.exists():
        pytest.skip(f"{path} is absent")
    assert text_overlaps(plot_alignment(align(path, load_problem(ALIGNVN)))) == []


def test_without_problem_uses_the_file_and_says_what_it_assumed():
    path = PSINS / "d2_two_position.mat"
    if not path.exists():
        pytest.skip(f"{path} is absent")
    res = align(path)
    assert any("no problem given" in a for a in res.assumptions)
    # The assumed bias sigmas are wider than PSINS's datasheet values, the result stays sound.
    assert abs(res.truth["error"][2]) <= 3.0 * res.sigma[2]
    site = PSINS / "d2_two_position.mat"
    rec = read(site)
    bare = Recording(rec.times, rec.dtheta, rec.dvel, rec.sample_interval, "bare", "memory")
    with pytest.raises(Exception, match="names no site"):
        align(bare)


# -- the round trip: simulate --record, then align the files ----------------------------

@pytest.fixture(scope="module")
def paper_recordings():
    p = load_problem(PAPER)
    return p, record(p, reference_schedule(p), runs=(0, 2), seed=4)


@pytest.mark.parametrize("fmt", ["csv", "npz", "hdf5", "psins-mat"])
def test_round_trip_reproduces_the_simulator(paper_recordings, tmp_path, fmt):
    problem, recs = paper_recordings
    rec = recs[1]
    path = tmp_path / f"run{EXT[fmt]}"
    write(rec, path)
    res = align(path, problem, nominal="problem", progress=False)
    assert res.schedule_source == "log"
    # The simulator's own estimate of the run, from the same samples: equal to rounding.
    assert np.max(np.abs(res.reference["difference"])) < 1e-9 * units.ARCSEC
    # Linearised about the coarse estimate instead of the truth, the estimate moves a hair.
    est = align(path, problem, progress=False)
    assert np.max(np.abs(est.reference["difference"])) < 0.01 * est.sigma[2]
    assert abs(est.truth["error"][2]) <= 4.0 * est.sigma[2]


def test_round_trip_with_the_heading_free_stage(tmp_path):
    problem = load_problem(PROBLEMS / "mems.toml")
    rec = record(problem, reference_schedule(problem), runs=(1,), seed=2)[0]
    path = tmp_path / "mems.npz"
    write(rec, path)
    res = align(path, problem, nominal="problem", progress=False)
    assert res.first_stage["mode"] == "heading_free"
    assert np.max(np.abs(res.reference["difference"])) < 1e-9 * units.ARCSEC


def test_a_plan_that_starts_away_from_zero_aligns_from_its_log(tmp_path):
    """The gyros count turns from the lead-in's index angle: a 60/240 deg plan's log agrees with
    them turn for turn, and the body attitude comes out of the IMU's (C_b^n = C_s^n C_b^s)."""
    from schedopt.compare import equal_dwell_schedule
    problem = load_problem(PAPER)
    plan = equal_dwell_schedule(problem, np.radians([60.0, 240.0]), ["z", "z"])
    assert plan.positions[0].angle == pytest.approx(np.radians(60.0), rel=1e-15)
    rec = record(problem, plan, runs=(0,), seed=3)[0]
    path = tmp_path / "sixty.npz"
    write(rec, path)
    res = align(path, problem, nominal="problem", progress=False)
    assert res.schedule_source == "log"
    assert np.max(np.abs(res.reference["difference"])) < 1e-9 * units.ARCSEC
    est = align(path, problem, progress=False)
    assert abs(est.truth["error"][2]) <= 4.0 * est.sigma[2]
    assert abs(est.attitude[2] - res.attitude[2]) < 0.05 * est.sigma[2]


def test_cli_simulate_record_then_align(capsys, tmp_path):
    folder = tmp_path / "rec"
    code, out, _ = _run(capsys, "simulate", PAPER, "--runs", "3", "--seed", "7", "--record", "--format", "csv",
                        "--record-dir", folder, "--record-runs", "2", "--json", "--no-progress")
    assert code == 0
    files = json.loads(out)["recordings"]
    assert [Path(f).name for f in files] == ["paper_two_position_seed7_run0.csv", "paper_two_position_seed7_run1.csv"]
    code, out, _ = _run(capsys, "align", files[1], "--problem", PAPER, "--nominal", "problem", "--json",
                        "--no-progress")
    assert code == 0
    d = json.loads(out)
    assert max(abs(v) for v in d["reference"]["difference_arcsec"].values()) < 1e-9
    code, _, err = _run(capsys, "simulate", PAPER, "--runs", "2", "--format", "csv")
    assert code == 2 and "--record" in err


def test_log_that_contradicts_the_gyros_is_refused(paper_recordings):
    problem, recs = paper_recordings
    rec = recs[0]
    meta = dict(rec.metadata)
    sched = dict(meta["schedule"])
    sched["positions"] = [dict(sched["positions"][0]), dict(sched["positions"][1], angle_rad=np.pi / 2,
                                                            angle_deg=90.0)]
    meta["schedule"] = sched
    bad = Recording(rec.times, rec.dtheta, rec.dvel, rec.sample_interval, "bad log", "memory", None, meta)
    with pytest.raises(Exception, match="logged angle 90"):
        align(bad, problem, schedule_source="log")
    # The detected schedule does not need the log.
    assert align(bad, problem, schedule_source="detected").schedule_source == "detected"


def test_data_table_of_a_problem_describes_the_file(paper_recordings, tmp_path):
    problem, recs = paper_recordings
    rec = recs[0]
    # The same data written forward-right-down, in deg and deg/s... as rates.
    d = schedopt_layout("csv", "rates").replace(axes="frd", gyro_unit="deg/s", accel_unit="g")
    path = tmp_path / "frd.csv"
    write(rec, path, d)
    text = PAPER.read_text() + '\n[data]\nformat = "csv"\nkind = "rates"\naxes = "frd"\ngyro_unit = "deg/s"\n' \
        'accel_unit = "g"\n'
    prob_file = tmp_path / "with_data.toml"
    prob_file.write_text(text)
    a = align(path, load_problem(prob_file), nominal="problem")
    b = align(rec, problem, nominal="problem")
    assert np.max(np.abs(a.attitude - b.attitude)) < 1e-6 * units.ARCSEC
    # The same through flags.
    code = main(["align", str(path), "--problem", str(PAPER), "--data", "kind=rates", "--data", "axes=frd",
                 "--data", "gyro_unit=deg/s", "--data", "accel_unit=g", "--no-progress", "--json",
                 "--nominal", "problem"])
    assert code == 0


# -- bad data: a clear error, exit 2, nothing written ------------------------------------

@pytest.fixture(scope="module")
def good_csv(paper_recordings, tmp_path_factory):
    _, recs = paper_recordings
    path = tmp_path_factory.mktemp("good") / "good.csv"
    write(recs[0], path, digits=12)
    return path


def _lines(path):
    text = path.read_text().splitlines(keepends=True)
    head = sum(1 for line in text if line.startswith("#") or not line[:1].lstrip("-").replace(".", "")[:1].isdigit())
    return text, head


def _corrupt_nan(text, head):
    row = text[head + 1000].split(",")
    row[2] = "nan"
    text[head + 1000] = ",".join(row)
    return text


def _corrupt_gap(text, head):
    del text[head + 5000:head + 5003]
    return text


def _corrupt_jump(text, head):
    text[head + 7000] = text[head + 6999]
    return text


def _corrupt_truncated(text, head):
    last = text[head + 20000]
    return text[:head + 20000] + [last[: len(last) // 3]]


def _corrupt_sway(text, head):
    rows = np.array([[float(x) for x in line.split(",")] for line in text[head:]])
    t = rows[:, 0]
    # A 0.5 Hz rocking of 20 arcsec about x: the base is not static.
    rate = 20 * units.ARCSEC * 2 * np.pi * 0.5 * np.cos(2 * np.pi * 0.5 * t)
    rows[:, 1] += rate * 0.01
    out = text[:head] + [",".join(repr(float(x)) for x in r) + "\n" for r in rows]
    return out


CORRUPTIONS = {
    "nan": (_corrupt_nan, r"sample 1000.*nan", []),
    "gap": (_corrupt_gap, r"time gap", []),
    "jump": (_corrupt_jump, r"time (does not increase|jumps)", []),
    "truncated": (_corrupt_truncated, r"(line|row|field|column|sample)", []),
    "rates_as_increments": (None, r"rates or specific forces read as increments|increments read as rates",
                            ["--data", "kind=rates", "--data", 'gyro_columns=["dtheta_x_rad","dtheta_y_rad","dtheta_z_rad"]',
                             "--data", 'accel_columns=["dvel_x_mps","dvel_y_mps","dvel_z_mps"]']),
    "degrees_as_radians": (None, r"radians read as degrees|degrees read as radians", ["--data", "gyro_unit=deg"]),
    "not_static": (_corrupt_sway, r"not static", []),
}


@pytest.mark.parametrize("case", sorted(CORRUPTIONS))
def test_bad_data_exit_2_and_nothing_written(capsys, tmp_path, good_csv, case):
    change, pattern, flags = CORRUPTIONS[case]
    path = tmp_path / "bad.csv"
    if change is None:
        shutil.copy(good_csv, path)
    else:
        text, head = _lines(good_csv)
        path.write_text("".join(change(list(text), head)))
    out_dir = tmp_path / "out"
    code, out, err = _run(capsys, "align", path, "--problem", PAPER, "--out", out_dir, "--json", "--no-progress",
                          *flags)
    assert code == 2, err
    e = json.loads(out)["error"]
    assert e["message"] and str(path) in (e["file"] or "")
    import re
    assert re.search(pattern, f"{e['key']}: {e['message']}", re.I), e
    assert not out_dir.exists() or not any(out_dir.iterdir())


@pytest.mark.parametrize("static_s, coarse_s, pattern", [(8.0, 5.0, "needs at least 10"),
                                                         (None, 200.0, "shorter than the lead-in of 200 s")])
def test_too_short_lead_in(capsys, tmp_path, paper_recordings, static_s, coarse_s, pattern):
    _, recs = paper_recordings
    rec = recs[0]
    if static_s is not None:
        # The recording starts static_s seconds before the first turn.
        first_turn = 60.0 + 116.5
        rec = rec.slice(rec.index(first_turn - static_s), len(rec))
        rec = Recording(rec.times, rec.dtheta, rec.dvel, rec.sample_interval, "late start", "memory", None,
                        {"site": rec.metadata["site"]})
    path = tmp_path / "lead.npz"
    write(rec, path)
    prob = tmp_path / "p.toml"
    prob.write_text(PAPER.read_text().replace("coarse_s = 60.0", f"coarse_s = {coarse_s}"))
    code, out, err = _run(capsys, "align", path, "--problem", prob, "--json", "--no-progress")
    assert code == 2, err
    e = json.loads(out)["error"]
    assert pattern in f"{e['key']} {e['message']}", e


def test_missing_file_and_bad_flag(capsys, tmp_path):
    code, out, _ = _run(capsys, "align", tmp_path / "none.csv", "--json")
    assert code == 2 and "no such file" in json.loads(out)["error"]["message"]
    code, out, _ = _run(capsys, "align", PSINS / "d2_two_position.mat", "--data", "axes", "--json")
    assert code == 2 and json.loads(out)["error"]["key"] == "--data"
    code, out, _ = _run(capsys, "align", PSINS / "d2_two_position.mat", "--data", "axes=xyz", "--json")
    assert code == 2 and json.loads(out)["error"]["key"] == "data.axes"

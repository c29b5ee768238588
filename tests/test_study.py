"""Design studies: parsing, point identity and seeds, journal and resume, backends agreeing."""

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from numpy.testing import assert_allclose

from schedopt import units
from schedopt.cli import main
from schedopt.problem import ProblemError, load_problem
from schedopt.study import Journal, load_study, parse_study, run_study
from schedopt.study.runner import JOURNAL, TABLE

from conftest import FULL, PROBLEMS, ROOT

PAPER = PROBLEMS / "paper_two_position.toml"
SHIPPED = ROOT / "studies" / "alignment_time_positions.toml"

# A small study that designs quickly: short fine times, drift objective, few starts.
SMALL = f"""
[study]
name = "small"
base = "{PAPER.as_posix()}"
seed = 11

[set]
"objective.kind" = "drift"
"solver.starts" = 2

[sweep]
"alignment.fine_s" = [60, 90, 120]
"family.positions" = [1, 2]
"""


def _write(tmp_path, text, name="study.toml"):
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def _study(tmp_path, text=SMALL):
    return load_study(_write(tmp_path, text))


def _lines(path):
    return [json.loads(x) for x in path.read_text(encoding="utf-8").splitlines() if x.strip()]


# -- parsing ----------------------------------------------------------------------

def test_ranges_product_order_and_units(tmp_path):
    s = _study(tmp_path, f"""
[study]
base = "{PAPER.as_posix()}"
[sweep]
site = {{latitude_deg = {{start = 0, stop = 80, step = 20}}}}
"alignment.fine_s" = {{start = 60.0, stop = 900.0, num = 8}}
"family.positions" = {{start = 1, stop = 3, num = 3}}
""")
    assert [a.key for a in s.axes] == ["site.latitude_deg", "alignment.fine_s", "family.positions"]
    assert s.axes[0].values == (0, 20, 40, 60, 80)
    assert s.axes[1].values == (60.0, 180.0, 300.0, 420.0, 540.0, 660.0, 780.0, 900.0)
    assert s.axes[2].values == (1, 2, 3) and all(isinstance(v, int) for v in s.axes[2].values)
    assert [a.unit for a in s.axes] == ["deg", "s", ""]
    assert len(s.points) == 5 * 8 * 3
    # first axis outermost, last innermost
    assert s.points[0].params == {"site.latitude_deg": 0, "alignment.fine_s": 60.0, "family.positions": 1}
    assert s.points[1].params["family.positions"] == 2
    assert s.points[3].params["alignment.fine_s"] == 180.0
    assert s.points[24].params["site.latitude_deg"] == 20
    p = s.problem(s.points[-1])
    assert_allclose(p.site.latitude, 80 * units.DEG, rtol=1e-15)
    assert p.alignment.fine_time == 900.0 and p.family.positions == 3
    assert p.reference is None  # the base's [reference] plan is dropped


def test_step_range_stops_on_grid_and_rounds(tmp_path):
    s = _study(tmp_path, f"""
[study]
base = "{PAPER.as_posix()}"
[sweep]
"alignment.fine_s" = {{start = 60, stop = 100, step = 0.1}}
""")
    v = s.axes[0].values
    assert len(v) == 401 and v[0] == 60.0 and v[-1] == 100.0
    assert v[3] == 60.3  # 12 significant digits remove the binary residue


def test_nested_and_quoted_keys_give_the_same_points(tmp_path):
    a = _study(tmp_path, f"""
[study]
base = "{PAPER.as_posix()}"
[sweep]
"site.latitude_deg" = [10, 30]
"imu.gyro.bias_dph" = [0.01]
""")
    b = load_study(_write(tmp_path, f"""
[study]
base = "{PAPER.as_posix()}"
[sweep.site]
latitude_deg = [10, 30]
[sweep.imu.gyro]
bias_dph = [0.01]
""", "b.toml"))
    assert [p.id for p in a.points] == [p.id for p in b.points]
    assert [p.seed for p in a.points] == [p.seed for p in b.points]


def test_point_id_and_seed_depend_on_the_changes_only(tmp_path):
    a = _study(tmp_path, f"""
[study]
base = "{PAPER.as_posix()}"
seed = 5
[sweep]
"site.latitude_deg" = [10, 30]
"family.positions" = [2, 3]
""")
    # Other axis order and an extra value: the common points keep id and seed.
    b = load_study(_write(tmp_path, f"""
[study]
base = "{PAPER.as_posix()}"
seed = 5
[sweep]
"family.positions" = [3, 2]
"site.latitude_deg" = [30, 10, 50]
""", "b.toml"))
    ids_a = {p.id: p.seed for p in a.points}
    ids_b = {p.id: p.seed for p in b.points}
    assert len(ids_a) == 4 and len(ids_b) == 6
    assert all(ids_b[k] == v for k, v in ids_a.items())
    # the seed is SeedSequence(study seed, id) -> uint32
    p = a.points[0]
    want = np.random.SeedSequence(5, spawn_key=(int(p.id, 16),)).generate_state(1, dtype=np.uint32)[0]
    assert p.seed == int(want)
    c = load_study(_write(tmp_path, f"""
[study]
base = "{PAPER.as_posix()}"
seed = 6
[sweep]
"site.latitude_deg" = [10, 30]
"family.positions" = [2, 3]
""", "c.toml"))
    assert [q.id for q in c.points] == [q.id for q in a.points]
    assert all(q.seed != p.seed for q, p in zip(c.points, a.points))
    assert c.fingerprint != a.fingerprint


def test_grades_set_and_axes_lists(tmp_path):
    s = _study(tmp_path, f"""
[study]
base = "{PAPER.as_posix()}"
[set]
"objective.kind" = "heading"
[sweep]
"mechanism.axes" = [["z"], ["z", "x"]]
imu = {{grade = ["navigation", "tactical"]}}
[grades.navigation]
"gyro.bias_dph" = 0.005
"accel.bias_ug" = 30.0
[grades.tactical.gyro]
bias_dph = 1.0
arw_dpsh = 0.05
""")
    assert len(s.points) == 4
    p = s.problem(s.points[3])
    assert p.mechanism.axes == ("z", "x") and p.family.axes == ("z", "x")
    assert_allclose(p.imu.gyro.bias, 1.0 * units.DPH, rtol=1e-15)
    assert_allclose(p.imu.gyro.noise, 0.05 * units.DPSH, rtol=1e-15)
    assert p.objective.kind == "heading"
    q = s.problem(s.points[0])
    assert_allclose(q.imu.accel.bias, 30.0 * units.UG, rtol=1e-15)
    assert s.points[3].overrides["imu.gyro.arw_dpsh"] == 0.05


@pytest.mark.parametrize("sweep, key, words", [
    ('"site.latitude_dgx" = [1]', "sweep.site.latitude_dgx", "unknown problem key"),
    ('"sit.latitude_deg" = [1]', "sweep.sit.latitude_deg", "unknown problem table"),
    ('"site.latitude_deg" = [10, 95]', "sweep.site.latitude_deg", "at point 1"),
    ('"family.positions" = [2.5]', "sweep.family.positions", "wrong type"),
    ('"site.latitude_deg" = 10', "sweep.site.latitude_deg", "must be a list"),
    ('"site.latitude_deg" = []', "sweep.site.latitude_deg", "at least one"),
    ('"site.latitude_deg" = [10, 10]', "sweep.site.latitude_deg", "twice"),
    ('"site.latitude_deg" = {start = 0, stop = 10}', "sweep.site.latitude_deg", "exactly one of num"),
    ('"site.latitude_deg" = {start = 0, stop = 10, step = -1}', "sweep.site.latitude_deg.step", "sign"),
    ('"site.latitude_deg" = {start = 0, stop = 10, num = 0}', "sweep.site.latitude_deg.num", ">= 1"),
    ('"reference.angles_deg" = [[0, 90]]', "sweep.reference.angles_deg", "not used"),
    ('"imu.grade" = ["navigation"]', "sweep.imu.grade", "unknown grade"),
    ('"mechanism.axes" = [["z", "y", "y"]]', "sweep.mechanism.axes", "repeat"),
])
def test_bad_sweeps_name_the_study_file_and_key(tmp_path, sweep, key, words):
    path = _write(tmp_path, f"""
[study]
base = "{PAPER.as_posix()}"
[sweep]
{sweep}
""")
    with pytest.raises(ProblemError) as e:
        load_study(path)
    assert e.value.source == str(path)
    assert e.value.key.startswith(key)
    assert words in str(e.value)


def test_identical_grades_are_refused(tmp_path):
    path = _write(tmp_path, f"""
[study]
base = "{PAPER.as_posix()}"
[sweep]
"imu.grade" = ["a", "b"]
[grades.a]
"gyro.bias_dph" = 0.01
[grades.b.gyro]
bias_dph = 0.01
""")
    with pytest.raises(ProblemError) as e:
        load_study(path)
    assert e.value.key == "sweep" and "points 0 and 1 are the same problem" in str(e.value)


def test_bad_study_tables(tmp_path):
    base = PAPER.as_posix()
    cases = [
        ("[study]\nbase = 'nope.toml'\n", "study.base", "cannot read"),
        ("[study]\nname = 'x'\n", "study.base", "missing"),
        (f"[study]\nbase = '{base}'\nseed = -1\n", "study.seed", ">= 0"),
        (f"[study]\nbase = '{base}'\nfoo = 1\n", "study.foo", "unknown key"),
        (f"[study]\nbase = '{base}'\n[swep]\n", "swep", "unknown table"),
        (f"[study]\nbase = '{base}'\n[set]\n'site.latitude_deg' = 95\n", "set.site.latitude_deg", "at point 0"),
        (f"[study]\nbase = '{base}'\n[set]\n'site.latitude_deg' = 9\n[sweep]\n'site.latitude_deg' = [1]\n",
         "set.site.latitude_deg", "also a sweep axis"),
        (f"[study]\nbase = '{base}'\n[sweep]\n'imu.grade' = ['a']\n[grades.a]\n'gyro.bias_dpx' = 1\n",
         "grades.a.imu.gyro.bias_dpx", "unknown problem key"),
        (f"[study]\nbase = '{base}'\n[sweep]\n'imu.grade' = ['a']\n[grades.a]\n'gyro.bias_dph' = -1\n",
         "grades.a.gyro.bias_dph", "at point 0"),
        (f"[study]\nbase = '{base}'\n[sweep]\n'imu.grade' = ['a']\n[grades.a]\n'site.latitude_deg' = 1\n",
         "grades.a.site.latitude_deg", "IMU keys only"),
        (f"[study]\nbase = '{base}'\n[set]\n'family.axes' = ['z']\n[sweep]\n'mechanism.axes' = [['z'], ['x']]\n",
         "set.family.axes", "at point 1"),
        (f"[study]\nbase = '{base}'\n[sweep]\n'site.latitude_deg' = [1]\n[[marks]]\nlabel = 'x'\n"
         "axis = 'alignment.fine_s'\nx = 1\nheading_sigma_arcsec = 3\n", "marks[0].axis", "not a sweep axis"),
    ]
    for i, (text, key, words) in enumerate(cases):
        path = _write(tmp_path, text, f"bad{i}.toml")
        with pytest.raises(ProblemError) as e:
            load_study(path)
        assert e.value.source == str(path), text
        assert e.value.key == key, (text, e.value.key)
        assert words in str(e.value), (text, str(e.value))


def test_base_relative_to_the_study_file(tmp_path):
    rel = os.path.relpath(PAPER, tmp_path)
    s = _study(tmp_path, f'[study]\nbase = "{rel}"\n[sweep]\n"site.latitude_deg" = [1]\n')
    assert os.path.samefile(s.base_path, PAPER)
    assert len(s.points) == 1


def test_shipped_study_is_the_papers_setup():
    s = load_study(SHIPPED)
    paper = load_problem(PAPER)
    assert s.axis_keys == ("alignment.fine_s", "family.positions")
    assert s.axes[1].values == (1, 2, 3)
    assert min(s.axes[0].values) == 60 and max(s.axes[0].values) == 600
    p = s.problem(s.points[0])
    assert p.site.latitude == paper.site.latitude  # 34.2 deg
    assert p.objective.kind == "heading"
    assert any(m.positions == 2 and m.x == 240 for m in s.marks)


# -- journal ------------------------------------------------------------------------

def test_journal_cuts_a_truncated_tail(tmp_path):
    j = Journal(tmp_path / JOURNAL)
    j.append({"id": "a", "v": 1})
    j.append({"id": "b", "v": 2})
    j.close()
    with open(j.path, "ab") as f:
        f.write(b'{"id": "c", "v"')  # killed mid-write
    records, ignored = j.read()
    assert [r["id"] for r in records] == ["a", "b"] and ignored == 1
    assert j.path.read_bytes().endswith(b"}\n")  # the tail is gone: appends start on a fresh line
    j.append({"id": "c", "v": 3})
    j.close()
    assert [r["id"] for r in _lines(j.path)] == ["a", "b", "c"]


def test_fingerprint_mismatch_is_refused(tmp_path):
    s = _study(tmp_path, SMALL.replace('"family.positions" = [1, 2]', '"family.positions" = [1]'))
    out = tmp_path / "out"
    j = Journal(out / JOURNAL)
    out.mkdir()
    j.append({"id": s.points[0].id, "index": 0, "fingerprint": "0123456789abcdef", "status": "optimal"})
    j.close()
    with pytest.raises(ProblemError) as e:
        run_study(s, out, workers=1, progress=False)
    assert "another study" in str(e.value) and e.value.source == str(out / JOURNAL)


# -- running ------------------------------------------------------------------------

def _check_once(out, study):
    ids = [r["id"] for r in _lines(out / JOURNAL)]
    assert sorted(ids) == sorted(p.id for p in study.points)  # every point exactly once


def test_rows_are_the_designer_values(tmp_path):
    from schedopt.design import design
    s = _study(tmp_path)
    res = run_study(s, tmp_path / "out", workers=1, progress=False)
    assert res.computed == len(s.points) == 6 and res.skipped == 0 and res.failed == 0
    _check_once(tmp_path / "out", s)
    for p, rec in zip(s.points, res.records):
        problem = s.problem(p)
        d = design(problem, seed=p.seed)  # the same problem and seed, outside the study
        assert rec["status"] == d.status and d.success
        got = [q["angle_deg"] for q in rec["schedule"]["positions"]]
        assert_allclose(got, d.schedule.angles / units.DEG, rtol=0, atol=1e-12)
        assert_allclose([q["dwell_s"] for q in rec["schedule"]["positions"]], d.schedule.dwells, rtol=1e-15, atol=0)
        for k in ("heading", "pitch", "roll"):
            assert_allclose(rec["metrics"]["predicted_sigma_arcsec"][k], d.metrics["predicted_sigma_arcsec"][k],
                            rtol=1e-12, atol=0)
        assert len(got) == p.params["family.positions"]
        assert_allclose(rec["schedule"]["total_s"], p.params["alignment.fine_s"], rtol=1e-9, atol=0)
    # one position leaves the horizontal drift (r = 1 on a level base); two cancel it
    r = {p.params["family.positions"]: rec["metrics"]["horizontal_drift_residual"]
         for p, rec in zip(s.points, res.records)}
    assert_allclose(r[1], 1.0, rtol=0, atol=1e-3) and r[2] < 0.01
    table = (tmp_path / "out" / TABLE).read_text().splitlines()
    assert len(table) == 1 + 6
    header = table[0].split(",")
    assert header[:5] == ["point", "id", "alignment.fine_s", "family.positions", "seed"]
    row = {h: v for h, v in zip(header, table[1].split(","))}
    assert float(row["angle_1_deg"]) == 0.0 and row["dwell_2_s"] == "" and row["positions"] == "1"
    assert float(row["dwell_1_s"]) == 60.0 and row["objective"] == "drift"
    meta = json.loads((tmp_path / "out" / "results.json").read_text())
    units_of = {c["name"]: c["unit"] for c in meta["columns"]}
    assert units_of["heading_sigma_arcsec"] == "arcsec" and units_of["alignment.fine_s"] == "s"
    assert [c["name"] for c in meta["columns"]] == header
    assert meta["points"] == 6 and meta["study"]["seed"] == 11
    assert meta["sweep"][0] == {"key": "alignment.fine_s", "values": [60, 90, 120], "unit": "s"}
    pngs = sorted(p.name for p in (tmp_path / "out").glob("*.png"))
    assert pngs == ["heading_sigma_vs_alignment_fine_s.png", "schedule_vs_alignment_fine_s.png"]
    for name in pngs:
        data = (tmp_path / "out" / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) < 200_000


def test_backends_give_identical_tables(tmp_path):
    distributed = pytest.importorskip("distributed")
    s = _study(tmp_path)
    serial = run_study(s, tmp_path / "serial", workers=1, progress=False)
    procs = run_study(s, tmp_path / "process", workers=2, progress=False)
    assert (serial.backend, procs.backend, procs.workers) == ("serial", "process", 2)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        dask = run_study(s, tmp_path / "dask", scheduler=cluster.scheduler_address, progress=False)
    assert dask.backend == "dask" and dask.workers == 2
    ref = (tmp_path / "serial" / TABLE).read_bytes()
    assert (tmp_path / "process" / TABLE).read_bytes() == ref
    assert (tmp_path / "dask" / TABLE).read_bytes() == ref
    for name in ("serial", "process", "dask"):
        _check_once(tmp_path / name, s)


def test_resume_computes_only_missing_points(tmp_path):
    s = _study(tmp_path)
    out = tmp_path / "out"
    full = run_study(s, tmp_path / "full", workers=1, progress=False)
    lines = (tmp_path / "full" / JOURNAL).read_text().splitlines(keepends=True)
    out.mkdir()
    # two points recorded, a third cut mid-line, then a point that raised (retried)
    err = dict(json.loads(lines[3]), status="error", message="RuntimeError: lost")
    (out / JOURNAL).write_text(lines[0] + lines[4] + json.dumps(err) + "\n" + lines[2][:40])
    res = run_study(s, out, workers=2, progress=False)
    assert res.skipped == 2 and res.computed == 4 and res.failed == 0
    recs = _lines(out / JOURNAL)
    assert len(recs) == 7 and [r["id"] for r in recs[:3]] == [json.loads(lines[i])["id"] for i in (0, 4, 3)]
    assert sorted(r["id"] for r in recs if r["status"] != "error") == sorted(p.id for p in s.points)
    assert (out / TABLE).read_bytes() == (tmp_path / "full" / TABLE).read_bytes()
    again = run_study(s, out, workers=2, progress=False)
    assert again.computed == 0 and again.skipped == 6 and again.backend == "serial"
    assert (out / TABLE).read_bytes() == (tmp_path / "full" / TABLE).read_bytes()
    assert full.records[0]["seed"] == s.points[0].seed
    # a longer sweep in the same folder computes only its new points, and its table is
    # that of the longer study (indices shifted by the inserted value)
    longer = load_study(_write(tmp_path, SMALL.replace("[60, 90, 120]", "[60, 75, 90, 120]"), "longer.toml"))
    more = run_study(longer, out, workers=1, progress=False)
    assert more.skipped == 6 and more.computed == 2
    assert [r["params"]["alignment.fine_s"] for r in more.records[2:4]] == [75, 75]
    fresh = run_study(longer, tmp_path / "fresh", workers=1, progress=False)
    assert fresh.computed == 8
    assert (out / TABLE).read_bytes() == (tmp_path / "fresh" / TABLE).read_bytes()


def test_one_run_per_folder(tmp_path):
    from schedopt.study.runner import _Lock
    s = _study(tmp_path)
    out = tmp_path / "out"
    out.mkdir()
    with _Lock(out):
        with pytest.raises(ProblemError) as e:
            run_study(s, out, workers=1, progress=False)
    assert "another schedopt study is writing" in str(e.value)
    assert not (out / JOURNAL).exists()


def test_schedule_figure_wraps_angles():
    from schedopt.study.figures import _orientation
    assert_allclose([_orientation(a) for a in (0.0, 359.9999, -180.0, 360.0, -360.0, 211.4, -188.9)],
                    [0.0, -0.0001, 180.0, 0.0, 0.0, 211.4, 171.1], rtol=0, atol=1e-9)


def _kill_midway(path, out, log_path):
    """Run the study in a subprocess and SIGKILL its main process once two points are
    recorded; returns the number of recorded points."""
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    with open(log_path, "w") as log:
        proc = subprocess.Popen([sys.executable, "-m", "schedopt", "study", str(path), "--out", str(out),
                                 "--workers", "2"], cwd=ROOT, env=env, start_new_session=True,
                                stdout=subprocess.DEVNULL, stderr=log)
        journal = out / JOURNAL
        deadline = time.monotonic() + 120
        try:
            while time.monotonic() < deadline and proc.poll() is None:
                if journal.exists() and journal.read_bytes().count(b"\n") >= 2:
                    break
                time.sleep(0.01)
            os.kill(proc.pid, signal.SIGKILL)  # the main process only: its workers must notice and exit
            proc.wait()
            gone = time.monotonic() + 20
            while time.monotonic() < gone:
                try:
                    os.killpg(proc.pid, 0)
                except ProcessLookupError:
                    break
                time.sleep(0.1)
            else:
                left = subprocess.run(["ps", "-o", "pid,stat,cmd", "-g", str(proc.pid)], capture_output=True,
                                      text=True)
                pytest.fail("worker processes outlived the killed study:\n" + left.stdout)
        finally:
            try:
                os.killpg(proc.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
    return journal.read_bytes().count(b"\n") if journal.exists() else 0


def test_a_killed_study_resumes_with_every_point_once(tmp_path):
    text = SMALL.replace('[60, 90, 120]', '[60, 75, 90, 105, 120, 135]')
    path = _write(tmp_path, text)
    s = load_study(path)
    for attempt in range(3):
        out = tmp_path / f"killed{attempt}"
        recorded = _kill_midway(path, out, tmp_path / "stderr.txt")
        if recorded < len(s.points):
            break  # else the kill came after the end (a starved test runner): try again
    assert 2 <= recorded < len(s.points), (tmp_path / "stderr.txt").read_text()
    res = run_study(s, out, workers=2, progress=False)
    assert res.skipped == recorded and res.computed == len(s.points) - recorded
    _check_once(out, s)
    ref = run_study(s, tmp_path / "ref", workers=1, progress=False)
    assert (out / TABLE).read_bytes() == (tmp_path / "ref" / TABLE).read_bytes()
    assert ref.computed == len(s.points)


def test_simulated_study_has_monte_carlo_columns(tmp_path):
    from schedopt.sim import simulate
    s = _study(tmp_path, SMALL.replace("seed = 11", "seed = 11\nsimulate = true\nruns = 4")
               .replace('[60, 90, 120]', '[60]').replace("[1, 2]", "[2]"))
    res = run_study(s, tmp_path / "out", workers=1, progress=False)
    assert res.failed == 0
    p, rec = s.points[0], res.records[0]
    from schedopt.schedule import Schedule
    problem = s.problem(p)
    schedule = Schedule.from_dict(rec["schedule"], problem.mechanism)
    want = simulate(problem, schedule, runs=4, seed=p.seed).to_dict()
    got = rec["simulation"]
    assert got["runs"] == 4
    assert_allclose(got["heading_error_arcsec"]["one_sigma"], want["heading_error_arcsec"]["one_sigma"],
                    rtol=1e-12, atol=0)
    header = (tmp_path / "out" / TABLE).read_text().splitlines()[0].split(",")
    assert "sim_heading_one_sigma_arcsec" in header and "sim_nees_consistent" in header


# -- command line --------------------------------------------------------------------

def test_cli_json_resume_and_errors(tmp_path, capsys):
    path = _write(tmp_path, SMALL.replace('"family.positions" = [1, 2]', '"family.positions" = [1]'))
    out = tmp_path / "out"
    code = main(["study", str(path), "--out", str(out), "--workers", "1", "--json"])
    d = json.loads(capsys.readouterr().out)
    assert code == 0
    assert {k: d[k] for k in ("points", "finished", "skipped", "failed")} == \
        {"points": 3, "finished": 3, "skipped": 0, "failed": 0}
    assert d["files"]["table"] == str(out / TABLE) and d["wall_s"] > 0
    code = main(["study", str(path), "--out", str(out), "--json"])
    d = json.loads(capsys.readouterr().out)
    assert code == 0 and d["finished"] == 0 and d["skipped"] == 3

    assert main(["study", str(path), "--out", str(out), "--dry-run", "--json"]) == 0
    pts = json.loads(capsys.readouterr().out)["points"]
    assert [p["params"]["alignment.fine_s"] for p in pts] == [60, 90, 120]

    assert main(["study", str(path), "--out", str(out), "--workers", "2", "--scheduler", "tcp://x:1"]) == 2
    assert "--workers" in capsys.readouterr().err
    bad = _write(tmp_path, SMALL.replace("fine_s", "fine_x"), "bad.toml")
    assert main(["study", str(bad), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert str(bad) in err and "sweep.alignment.fine_x" in err
    other = _write(tmp_path, SMALL.replace('"family.positions" = [1, 2]', '"family.positions" = [1]')
                   .replace("seed = 11", "seed = 12"), "other.toml")
    assert main(["study", str(other), "--out", str(out)]) == 2
    assert "another study" in capsys.readouterr().err


# -- the shipped study: the known trend --------------------------------------------

def _trend_checks(study, records):
    """One position levels off at the east-drift limit; two and three keep improving."""
    paper = load_problem(PAPER)
    w_cos = 7.292115e-5 * np.cos(paper.site.latitude)
    bias_limit = paper.imu.gyro.bias[0] / w_cos / units.ARCSEC  # eps_E / (W cos L), 82.9 arcsec

    def arw_limit(t):
        return paper.imu.gyro.noise / (w_cos * np.sqrt(t)) / units.ARCSEC

    h = {}
    for p, rec in zip(study.points, records):
        assert rec["status"] in ("optimal", "locally_optimal"), rec["message"]
        h[p.params["family.positions"], p.params["alignment.fine_s"]] = \
            rec["metrics"]["predicted_sigma_arcsec"]["heading"]
    times = sorted({t for _, t in h})
    t_end = times[-1]
    for t in times:
        assert h[1, t] >= bias_limit  # one position cannot observe the east drift
    # long alignment: the unobservable drift and the ARW add in quadrature
    assert_allclose(h[1, t_end], np.hypot(bias_limit, arw_limit(t_end)), rtol=0.02, atol=0)
    for n in sorted({n for n, _ in h if n > 1}):
        seq = [h[n, t] for t in times]
        assert all(a > b for a, b in zip(seq, seq[1:]))  # keeps falling with time
        assert h[n, t_end] < bias_limit / 3
        assert_allclose(h[n, t_end], arw_limit(t_end), rtol=0.12, atol=0)  # ARW-limited


def test_shipped_study_trend_reduced(tmp_path):
    import tomllib
    data = tomllib.loads(SHIPPED.read_text(encoding="utf-8"))
    data["study"]["simulate"] = False
    data["set"] = {"objective.kind": "drift", "solver.starts": 2}  # fast; the heading design runs in full
    data["sweep"] = {"alignment.fine_s": [150, 600], "family.positions": [1, 2]}
    study = parse_study(data, str(SHIPPED))
    res = run_study(study, tmp_path / "out", workers=1, progress=False)
    _trend_checks(study, res.records)


@pytest.mark.slow
@pytest.mark.skipif(not FULL, reason="the full shipped study takes about a minute on 2 cores; SCHEDOPT_FULL=1")
def test_shipped_study_trend_full(tmp_path):
    study = load_study(SHIPPED)
    res = run_study(study, tmp_path / "out", progress=False)
    _trend_checks(study, res.records)
    for rec in res.records:  # Monte Carlo 1-sigma of 100 runs: sampling error about 7 %
        mc = rec["simulation"]["heading_error_arcsec"]["one_sigma"]
        assert_allclose(mc, rec["metrics"]["predicted_sigma_arcsec"]["heading"], rtol=0.3, atol=0)


def test_the_documented_example_parses():
    import tomllib
    import schedopt.study.spec as spec
    doc = spec.__doc__
    text = "\n".join(line[4:] for line in doc[doc.index("[study]") - 4:doc.index("Keys are")].splitlines())
    s = parse_study(tomllib.loads(text), str(ROOT / "studies" / "example.toml"))
    assert len(s.points) == 5 * 8 * 3 * 2 * 2
    p = s.problem(s.points[-1])
    assert p.mechanism.axes == ("z", "x") and p.family.positions == 3
    assert_allclose(p.imu.gyro.noise, 0.02 * units.DPSH, rtol=1e-15)


def test_target_sweep_of_minimum_time_designs(tmp_path):
    # The shortest alignment for each heading target (the study's figure of minimum time
    # against target); a target no time up to the bound meets is infeasible, drawn at the bound.
    text = f"""
[study]
name = "targets"
base = "{PAPER.as_posix()}"
seed = 3
[set]
"objective.kind" = "heading"
"objective.min_time" = true
"alignment.fine_s" = 600.0
[sweep]
"objective.heading_target_arcsec" = [15, 30, 40]
"""
    s = _study(tmp_path, text)
    res = run_study(s, tmp_path / "out", workers=1, progress=False)
    import csv
    rows = list(csv.DictReader((tmp_path / "out" / TABLE).open()))
    by = {float(r["objective.heading_target_arcsec"]): r for r in rows}
    assert by[15.0]["status"] == "infeasible" and by[15.0]["min_time_s"] == ""
    assert float(by[15.0]["best_at_bound_arcsec"]) > 15.0
    t30, t40 = float(by[30.0]["min_time_s"]), float(by[40.0]["min_time_s"])
    assert t40 < t30 < 600.0
    assert float(by[30.0]["heading_sigma_arcsec"]) <= 30.0 and float(by[30.0]["total_s"]) == t30
    assert (tmp_path / "out" / "min_time_vs_objective_heading_target_arcsec.png").exists()
    meta = json.loads((tmp_path / "out" / "results.json").read_text())
    assert {c["name"]: c["unit"] for c in meta["columns"]}["min_time_s"] == "s"
    assert res.failed == 0

"""Reports (schedopt.report, schedopt report): content, figures, atomic output, a real browser."""

import base64
import html.parser
import importlib
import json
import os
import platform
import re
import shutil
import signal
import struct
import subprocess
import sys
import tempfile
import time
from types import SimpleNamespace

import matplotlib.pyplot as plt
import numpy as np
import pytest
from numpy.testing import assert_allclose

from scipy import stats as sps

from conftest import PROBLEMS, ROOT, make_problem
from schedopt import compare as C
from schedopt import figures as SF
from schedopt import report as R
from schedopt import units
from schedopt.cli import main
from schedopt.equivalent import integrated_gyro_drift
from schedopt.covariance import predict
from schedopt.observability import analyze
from schedopt.problem import ProblemError, describe, load_problem
from schedopt.report import figures as F
from schedopt.schedule import Schedule

RUNS = 4


def _have(module, name):
    try:
        return hasattr(importlib.import_module(module), name)
    except ImportError:
        return False


DESIGN = _have("schedopt.design", "design")


def _short():
    """60 s fine alignment, level, a 7 s 180 deg turn."""
    return make_problem(fine=60.0)


def _plans(problem, tmp_path):
    std = C.standard_plans(problem)
    plans = [p for p in std.plans if p.name in ("0/180", "0/120/240")]
    single = Schedule.from_angles([0.0], [60.0], problem.mechanism)
    single.save(tmp_path / "single.json")
    plans += C.plans_from_file(problem, tmp_path / "single.json").plans
    return C.PlanSet(plans, std.skipped)


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    """One simulated report shared by the content tests."""
    tmp = tmp_path_factory.mktemp("report")
    problem = _short()
    rep = R.build_report(problem, tmp / "out", _plans(problem, tmp), simulate=True, runs=RUNS, seed=7,
                         sort="predicted_sigma_arcsec.heading")
    return rep


def _png_size(data):
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    return struct.unpack(">II", data[16:24])


class _Tags(html.parser.HTMLParser):
    def __init__(self):
        super().__init__()
        self.tags = []

    def handle_starttag(self, tag, attrs):
        self.tags.append((tag, dict(attrs)))


def _tags(text):
    p = _Tags()
    p.feed(text)
    return p.tags


# -- content -----------------------------------------------------------------------------
def test_results_json_reads_back(built):
    data = json.loads(built.results.read_text())
    assert data == built.data
    assert data["version"] == R.RESULTS_VERSION
    comp = data["comparison"]
    assert comp["problem"] == "test" and comp["sort"] == {"column": "predicted_sigma_arcsec.heading",
                                                          "descending": False}
    assert comp["rows"] == json.loads(json.dumps(built.comparison.rows))
    assert [r["name"] for r in comp["rows"]] == [p["name"] for p in data["plans"]]
    heads = [r["predicted_sigma_arcsec"]["heading"] for r in comp["rows"]]
    assert heads == sorted(heads)
    assert {"0/180/0", "0/90/180/270"}.isdisjoint(r["name"] for r in comp["rows"])
    assert data["monte_carlo"] == {"runs": RUNS, "seed": 7}
    for plan, row in zip(data["plans"], comp["rows"]):
        assert set(plan) >= {"name", "source", "problem", "schedule", "metrics", "observability", "simulation",
                             "design"}
        assert plan["observability"]["rank"] == row["observability_rank"]
        assert plan["metrics"]["predicted_sigma_arcsec"] == row["predicted_sigma_arcsec"]
        assert len(plan["schedule"]["positions"]) == row["positions"]
        e = np.array(plan["simulation"]["errors_arcsec"])
        assert e.shape == (RUNS, 3)
        # The row's Monte Carlo RMS is the RMS of the stored heading errors.
        assert_allclose(row["mc_heading_rms_arcsec"], np.sqrt(np.mean(e[:, 2] ** 2)), rtol=1e-12, atol=0)
        assert row["mc_runs"] == RUNS and row["mc_seed"] == 7
        assert plan["design"] is None
        # 95 % intervals from the stored errors, straight from the chi-square and t quantiles.
        h = e[:, 2]
        s2 = np.sum(h**2)
        assert_allclose(row["mc_heading_rms_ci95_arcsec"],
                        np.sqrt(s2 / sps.chi2.ppf([0.975, 0.025], RUNS)), rtol=1e-9, atol=0)
        assert row["mc_heading_one_sigma_ci95_arcsec"] == row["mc_heading_rms_ci95_arcsec"]
        half = sps.t.ppf(0.975, RUNS - 1) * np.std(h, ddof=1) / np.sqrt(RUNS)
        assert_allclose(row["mc_heading_mean_ci95_arcsec"], [np.mean(h) - half, np.mean(h) + half],
                        rtol=1e-9, atol=1e-9)
        ratio = plan["predicted_to_prior_sigma"]
        assert set(ratio) == {s["name"] for s in plan["observability"]["states"]}
        for state in plan["observability"]["states"]:
            assert_allclose(ratio[state["name"]] ** 2 + state["covariance_degree"], 1.0, rtol=0, atol=1e-12)
    # The best Monte Carlo plan and the F-test marks against it.
    best = min(comp["rows"], key=lambda r: r["mc_heading_rms_arcsec"])
    st = data["statistics"]
    assert st["confidence"] == 0.95 and st["best_plan"] == best["name"]
    for row in comp["rows"]:
        assert row["mc_heading_best_plan"] == best["name"]
        p = 2 * min(sps.f.cdf((row["mc_heading_rms_arcsec"] / best["mc_heading_rms_arcsec"]) ** 2, RUNS, RUNS),
                    sps.f.sf((row["mc_heading_rms_arcsec"] / best["mc_heading_rms_arcsec"]) ** 2, RUNS, RUNS))
        assert_allclose(row["mc_heading_f_test_p"], min(p, 1.0), rtol=1e-9, atol=1e-12)
        assert row["mc_heading_not_distinguishable_from_best"] == (row is best or p >= 0.05)
        assert (row["name"] in st["not_distinguishable"]) == row["mc_heading_not_distinguishable_from_best"]
    # The observability grid shows the best predicted heading; the table holds every plan.
    grid = min(comp["rows"], key=lambda r: r["predicted_sigma_arcsec"]["heading"])["name"]
    assert data["observability_grid"]["plan"] == grid
    assert f"Observability: {grid}" in [f["title"] for f in data["figures"]]
    tab = data["observability_table"]
    assert tab["plans"] == [r["name"] for r in comp["rows"]]
    for plan, degrees in zip(data["plans"], tab["degree"]):
        assert degrees == [s["degree"] for s in plan["observability"]["states"]]
    single = next(r for r in comp["rows"] if r["name"] == "single")
    assert_allclose(single["horizontal_drift_residual"], 1.0, rtol=0, atol=1e-12)
    assert single["source"] == "schedule"
    sw = data["software"]
    assert set(sw) == {"python", "schedopt", "numpy", "scipy", "casadi", "cvxpy", "matplotlib", "jinja2",
                       "platform"}
    assert sw["python"] == platform.python_version() and sw["numpy"] == np.__version__
    # Problem summary with units: every key of describe(), with its unit.
    for sec, rows in describe(_short()).items():
        for key, _, unit in rows:
            assert data["problem"][sec][key]["unit"] == unit
    assert data["problem"]["site"]["latitude_deg"] == {"value": 34.2, "unit": "deg"}
    assert [f["file"] for f in data["figures"]] == [str(p.relative_to(built.out_dir)) for p in built.figures]


def test_figures_are_the_expected_pngs(built):
    ids = [f["id"] for f in built.data["figures"]]
    # One observability grid (not one per plan) and the plans x states map.
    assert ids == ["timeline", "drift", "observability", "observability_map", "heading_sigma",
                   "monte_carlo_intervals", "monte_carlo"]
    for path in built.figures:
        w, h = _png_size(path.read_bytes())
        # 6.5 in at 150 dpi: print size for a text width.
        assert w == round(F.WIDTH_IN * F.DPI) and h > 100


def test_html_is_self_contained(built):
    text = built.html.read_text()
    tags = _tags(text)
    imgs = [a for t, a in tags if t == "img"]
    assert len(imgs) == len(built.figures)
    for attrs, path in zip(imgs, built.figures):
        src = attrs["src"]
        assert src.startswith("data:image/png;base64,")
        assert base64.b64decode(src.split(",", 1)[1]) == path.read_bytes()
        assert attrs["alt"]
    for t, a in tags:
        assert t not in ("link", "iframe", "object", "embed")
        assert not (t == "script" and "src" in a)
        for k in ("src", "href"):
            assert not a.get(k, "").startswith(("http:", "https:", "//", "file:")), (t, a)
    assert "url(" not in text and "@import" not in text and "@font-face" not in text
    for row in built.comparison.rows:
        assert f"<td>{row['name']}</td>" in text
    for title in ("1. Problem", "2. Comparison", "Schedule time line", "Equivalent horizontal drift",
                  "Observability", "Predicted heading accuracy", "Monte Carlo", "Solver details", "Software"):
        assert title in text, title
    assert "latitude_deg</td><td class=\"num\">34.2</td><td>deg</td>" in text
    best = built.data["statistics"]["best_plan"]
    assert f"Smallest Monte Carlo heading RMS: <strong>{best}</strong>" in text
    assert "two-sided F test" in text


def test_markdown_has_the_table_and_links_the_figures(built):
    text = built.markdown.read_text()
    links = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", text)
    assert links == [str(p.relative_to(built.out_dir)) for p in built.figures]
    assert all((built.out_dir / link).is_file() for link in links)
    header, cells = C.table_cells(built.comparison.rows)
    assert "| " + " | ".join(header) + " |" in text
    for line in cells:
        assert "| " + " | ".join(line) + " |" in text
    assert "| site | latitude_deg | 34.2 | deg |" in text
    assert "| attitude | pitch_deg | 0 (0° 00′ 00.00″) | deg |" in text
    assert f"Smallest Monte Carlo heading RMS: **{built.data['statistics']['best_plan']}**" in text


# -- figures -----------------------------------------------------------------------------
def test_horizontal_drift_history_known_answers():
    prob = make_problem(fine=120.0, heading=0.0, gyro_sf=50.0)
    s = C.standard_plans(prob).plans[0].schedule           # 0/180, 7 s turn
    t, d, integ = F.horizontal_drift_history(prob, s)
    g = prob.imu.gyro
    exact = integrated_gyro_drift(s, prob.attitude.mat_nb, prob.site.rate_n, g.bias, g.scale_factor,
                                  g.misalignment_matrix)
    # Trapezoidal rule against the exact quadrature (rotations sampled every 0.05 s).
    assert_allclose(integ[-1], exact[:2], rtol=1e-5, atol=1e-13)
    assert t[0] == 0.0 and t[-1] == s.total
    # Level, heading 0, one position: C_s^n = I, the drift is the bias itself.
    one = make_problem(fine=120.0, heading=0.0)
    single = Schedule.from_angles([0.0], [120.0], one.mechanism)
    t, d, integ = F.horizontal_drift_history(one, single)
    assert_allclose(d, np.broadcast_to(one.imu.gyro.bias[:2], d.shape), rtol=1e-14, atol=0)
    assert_allclose(integ[-1], one.imu.gyro.bias[:2] * 120.0, rtol=1e-13, atol=0)
    # 0/180 with instantaneous rotations cancels it exactly.
    flip = C.standard_plans(one, ideal_rotations=True).plans[0].schedule
    assert_allclose(F.horizontal_drift_history(one, flip)[2][-1], 0.0, rtol=0, atol=1e-18)


def _check_labels(fig, x_unit=True):
    axes = [a for a in fig.axes if a.get_visible()]
    assert axes
    for a in axes:
        assert re.search(r"\[.+\]", a.get_ylabel()), a.get_ylabel()
        for tick in a.get_xticklabels() + a.get_yticklabels():
            assert tick.get_fontsize() >= 8
    if x_unit:
        assert any(re.search(r"\[.+\]", a.get_xlabel()) for a in axes)


def test_report_figures_have_units_and_print_sizes(built):
    plans = [r.plan for r in built.comparison.results]
    for fig in (F.plot_schedule_timeline(plans), F.plot_equivalent_drift(plans),
                F.plot_mc_heading({r.plan.name: r.simulation for r in built.comparison.results})):
        assert fig.get_figwidth() == F.WIDTH_IN
        _check_labels(fig)
    mc = F.plot_mc_heading({"a": built.comparison.results[0].simulation})
    assert "arcsec" in mc.axes[0].get_xlabel()
    drift = F.plot_equivalent_drift(plans[:1])
    assert "deg/h" in drift.axes[0].get_ylabel() and "arcsec" in drift.axes[1].get_ylabel()
    # No pyplot figure is left open by a report.
    assert plt.get_fignums() == []


# -- legibility with 1 to 12 plans and 12 to 30 states -------------------------------------------
LONG = "paper_single_position: single position, a schedule file with a long name"


def _many_plans(problem, n):
    """``n`` plans: the standard ones, then 0/a two-position plans, one with a long name."""
    std = C.standard_plans(problem).plans
    plans = std[:n]
    k = 0
    while len(plans) < n:
        a = 15.0 + 20.0 * k
        s = Schedule.from_angles([0.0, np.radians(a)], [25.0, 25.0], problem.mechanism)
        plans.append(C.Plan(LONG if k == 0 else f"0/{a:g}", s, problem, "schedule"))
        k += 1
    return plans


def _mc_stand_ins(plans, runs=50, seed=11):
    """Monte Carlo results and rows built from seeded Gaussian heading errors (no simulation)."""
    rng = np.random.default_rng(seed)
    sims, rows = {}, []
    for k, p in enumerate(plans):
        sigma = (30.0 + 4.0 * k) * units.ARCSEC
        e = np.zeros((runs, 3))
        e[:, 2] = rng.normal(0.0, sigma, runs)
        sims[p.name] = SimpleNamespace(errors=e, predicted_sigma=np.array([1.0, 1.0, sigma * 1.05]))
        h = e[:, 2] / units.ARCSEC
        row = {"name": p.name, "axes": list(p.schedule.axes), "angles_deg": [0.0] * p.schedule.n_positions,
               "predicted_sigma_arcsec": {"heading": sigma * 1.05 / units.ARCSEC}, "mc_runs": runs,
               "mc_heading_mean_arcsec": float(np.mean(h)), "mc_heading_rms_arcsec": float(np.sqrt(np.mean(h**2))),
               "mc_heading_one_sigma_arcsec": float(np.sqrt(np.sum(h**2) / (runs - 1))) if runs > 1 else None}
        row.update(C.mc_intervals(h))
        rows.append(row)
    return sims, C.mark_best(rows)


@pytest.mark.parametrize("n_plans", [1, 3, 12])
def test_report_figures_are_legible_for_1_3_and_12_plans(n_plans):
    prob = _short()
    plans = _many_plans(prob, n_plans)
    assert len(plans) == n_plans
    sims, rows = _mc_stand_ins(plans)
    histories = {p.name: predict(p.problem, p.schedule) for p in plans}
    obs = {p.name: analyze(p.problem, p.schedule, history=histories[p.name], fisher=False) for p in plans}
    figs = {"timeline": F.plot_schedule_timeline(plans), "drift": F.plot_equivalent_drift(plans),
            "heading": F.plot_heading_sigma(histories), "map": F.plot_observability_map(obs),
            "grid": F.plot_observability(plans[-1].name, obs[plans[-1].name]),
            "intervals": F.plot_mc_intervals(rows), "histograms": F.plot_mc_heading(sims)}
    for name, fig in figs.items():
        assert fig.get_figwidth() == F.WIDTH_IN, name
        assert SF.text_overlaps(fig) == [], name
        # Twelve plans still fit a printed page or two.
        assert fig.get_figheight() < 14.0, name
    _check_labels(figs["timeline"])
    _check_labels(figs["histograms"])
    # The interval figure: one line per plan, the best one green, the marks as in the rows.
    ax = figs["intervals"].axes[0]
    assert len(ax.get_yticklabels()) == n_plans
    dots = [line for line in ax.get_lines() if line.get_marker() == "o"]
    colours = [line.get_color() for line in dots]
    assert colours == [F.VS_BEST_COLOURS[C.vs_best(r)] for r in rows]
    assert colours.count(F.VS_BEST_COLOURS["best"]) == 1
    assert "arcsec" in ax.get_xlabel() and "arcsec" in figs["intervals"].axes[1].get_xlabel()


@pytest.mark.parametrize("states", ["scale_factor", "misalignment"])
def test_report_observability_figures_are_legible_for_18_and_30_states(states):
    prob = make_problem(fine=60.0, states=states, gyro_sf=20.0, accel_sf=20.0)
    if states == "misalignment":
        mis = np.full(6, 20.0 * units.ARCSEC)
        prob = prob.replace(imu=prob.imu.replace(gyro=prob.imu.gyro.replace(misalignment=mis),
                                                 accel=prob.imu.accel.replace(misalignment=mis)))
    plans = _many_plans(prob, 12)
    obs = {p.name: analyze(p.problem, p.schedule, fisher=False) for p in plans}
    n = {"scale_factor": 18, "misalignment": 30}[states]
    assert {r.n_states for r in obs.values()} == {n}
    for fig in (F.plot_observability(LONG, obs[LONG]), F.plot_observability_map(obs)):
        assert fig.get_figwidth() == F.WIDTH_IN
        assert SF.text_overlaps(fig) == []
        assert fig.get_figheight() < 14.0


# -- atomic output ---------------------------------------------------------------------------
def _quick(problem, out, **kw):
    plans = [C.standard_plans(problem).plans[0]]
    return R.build_report(problem, out, plans, simulate=False, **kw)


def _leftovers(parent, name):
    return [p for p in os.listdir(parent) if p.startswith(f".{name}")]


def _snapshot(folder):
    return {str(p.relative_to(folder)): p.read_bytes() for p in folder.rglob("*") if p.is_file()}


def _interrupt(monkeypatch):
    def boom(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(F, "plot_observability", boom)


def test_interrupted_first_report_leaves_nothing(tmp_path, monkeypatch):
    _interrupt(monkeypatch)
    with pytest.raises(KeyboardInterrupt):
        _quick(_short(), tmp_path / "rep")
    assert os.listdir(tmp_path) == []


def test_interrupted_rerun_keeps_the_previous_report(tmp_path, monkeypatch):
    out = tmp_path / "rep"
    _quick(_short(), out, title="first")
    before = _snapshot(out)
    assert set(before) >= {"report.html", "report.md", "results.json"}
    with monkeypatch.context() as m:
        _interrupt(m)
        with pytest.raises(KeyboardInterrupt):
            _quick(_short(), out, title="second")
    assert _snapshot(out) == before
    assert _leftovers(tmp_path, "rep") == []
    # A complete rerun replaces it, both by the atomic swap and by the two-rename fallback.
    _quick(_short(), out, title="second")
    assert "<title>second</title>" in (out / "report.html").read_text()
    monkeypatch.setattr(R, "_exchange", lambda a, b: False)
    _quick(_short(), out, title="third")
    assert json.loads((out / "results.json").read_text())["title"] == "third"
    assert sorted(os.listdir(tmp_path)) == ["rep"]
    assert sorted(os.listdir(out)) == sorted(R.REPORT_ENTRIES)


def test_a_folder_with_other_files_is_refused(tmp_path):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "notes.txt").write_text("keep me")
    with pytest.raises(ProblemError, match="notes.txt"):
        _quick(_short(), out)
    assert os.listdir(out) == ["notes.txt"] and _leftovers(tmp_path, "mine") == []
    (tmp_path / "file").write_text("x")
    with pytest.raises(ProblemError, match="not a folder"):
        _quick(_short(), tmp_path / "file")


# -- command line ------------------------------------------------------------------------------
def test_cli_report(tmp_path, capsys):
    out = tmp_path / "cli"
    code = main(["report", str(PROBLEMS / "paper_single_position.toml"), "--no-design", "--no-standard",
                 "--no-simulate", "--out", str(out), "--json"])
    assert code == 0
    res = json.loads(capsys.readouterr().out)
    assert res["out"] == str(out) and len(res["rows"]) == 1
    assert res["rows"][0]["name"] == "single position"
    for key in ("html", "markdown", "results"):
        assert os.path.isfile(res["files"][key])
    data = json.loads((out / "results.json").read_text())
    assert data["monte_carlo"] is None and "monte_carlo" not in [f["id"] for f in data["figures"]]
    # The paper gives no noise densities: the report says which values were assumed.
    assert "imu.gyro.arw_dpsh" in [a["key"] for a in data["assumed"]]
    assert 'id="assumed"' in (out / "report.html").read_text()
    assert "Assumed, not given by the source" in (out / "report.md").read_text()
    assert main(["report", str(PROBLEMS / "paper_single_position.toml"), "--no-design", "--out", str(out),
                 "--runs", "0"]) == 2
    assert "--runs" in capsys.readouterr().err


@pytest.mark.skipif(not DESIGN, reason="schedopt.design.design is not available yet")
def test_report_with_a_designed_plan(tmp_path):
    prob = _short()
    plans = C.designed_plans(prob, positions=(2,), ideal_rotations=True)
    rep = R.build_report(prob, tmp_path / "d", plans, simulate=False)
    data = json.loads(rep.results.read_text())
    if plans.plans:
        (plan,) = data["plans"]
        assert plan["source"] == "designed" and plan["design"]["status"] is not None
        assert "solver" in plan["design"]
        assert plan["name"] in rep.html.read_text()
    else:
        assert data["comparison"]["skipped"][0]["reason"].startswith("design failed")


# -- a real browser ------------------------------------------------------------------------------
_PROBE = """<script>
window.addEventListener('load', function () {
  var imgs = Array.prototype.slice.call(document.images);
  var out = document.createElement('pre');
  out.id = 'probe';
  out.textContent = imgs.map(function (i) {
    return (i.complete ? 'C' : 'I') + i.naturalWidth + 'x' + i.naturalHeight;
  }).join(' ');
  document.body.appendChild(out);
});
</script>"""


def _chromium():
    for name in ("chromium", "chromium-browser"):
        path = shutil.which(name)
        if path:
            return path
    return "/usr/bin/chromium" if os.path.exists("/usr/bin/chromium") else None


def test_report_renders_in_a_headless_browser(built, tmp_path, capsys):
    exe = _chromium()
    if exe is None:
        reason = "chromium is not installed (Debian package 'chromium'; .ci/run installs it)"
        with capsys.disabled():
            print(f"\nSKIPPED browser test: {reason}")
        pytest.skip(reason)
    # Only the HTML file, away from figures/: whatever shows must be embedded.
    page = tmp_path / "alone.html"
    page.write_text(built.html.read_text().replace("</body>", _PROBE + "</body>"))
    with tempfile.TemporaryDirectory() as profile:
        proc = subprocess.run(
            [exe, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
             "--disable-background-networking", "--disable-component-update", "--disable-sync",
             "--disable-dev-shm-usage", "--host-resolver-rules=MAP * ~NOTFOUND", f"--user-data-dir={profile}",
             "--virtual-time-budget=10000", "--dump-dom", page.as_uri()],
            capture_output=True, text=True, timeout=120)
    m = re.search(r'<pre id="probe">([^<]*)</pre>', proc.stdout)
    assert m, f"no probe in the DOM (exit {proc.returncode}): {proc.stderr[-2000:]}"
    seen = m.group(1).split()
    expected = [f"C{w}x{h}" for w, h in (_png_size(p.read_bytes()) for p in built.figures)]
    assert seen == expected
    assert "Monte Carlo" in proc.stdout and "2. Comparison" in proc.stdout


def test_solver_details_of_a_designed_plan_are_reported(tmp_path):
    """The solver section, fed by a stand-in with the attributes of a DesignResult."""
    prob = _short()
    sched = C.standard_plans(prob).plans[0].schedule
    result = SimpleNamespace(status="locally_optimal", message="IPOPT: Solve_Succeeded", schedule=sched,
                             objective={"kind": "drift", "value": 1.25e-3},
                             solver={"starts": 8, "iterations": 311, "wall_s": 2.5})
    result.to_dict = lambda: {"status": result.status, "objective": result.objective, "solver": result.solver}
    plan = C.Plan("designed 2-position", sched, prob, "designed", "design(positions=2)", result)
    rep = R.build_report(prob, tmp_path / "d", [plan], simulate=False)
    data = json.loads(rep.results.read_text())
    d = data["plans"][0]["design"]
    assert d["status"] == "locally_optimal" and d["objective_value"] == 1.25e-3
    assert d["solver"] == {"starts": 8, "iterations": 311, "wall_s": 2.5}
    assert data["comparison"]["rows"][0]["design_status"] == "locally_optimal"
    text = rep.html.read_text()
    assert ("<td>designed 2-position</td><td>0/180</td><td>locally_optimal</td><td>IPOPT: Solve_Succeeded</td>"
            in text)
    assert "drift 0.00125" in text and ">311<" in text and ">2.50<" in text
    md_row = ("| designed 2-position | 0/180 | locally_optimal | IPOPT: Solve_Succeeded | drift 0.00125 "
              "| 8 | 311 | 2.50 |")
    assert md_row in rep.markdown.read_text()


def test_report_files_get_ordinary_permissions(tmp_path):
    mask = os.umask(0o022)
    try:
        out = tmp_path / "perm"
        _quick(_short(), out)
    finally:
        os.umask(mask)
    assert (out.stat().st_mode & 0o777) == 0o755
    assert ((out / "figures").stat().st_mode & 0o777) == 0o755
    for name in ("report.html", "report.md", "results.json"):
        assert ((out / name).stat().st_mode & 0o777) == 0o644


def test_a_terminated_report_command_leaves_nothing(tmp_path):
    """SIGTERM while the figures are drawn: no report folder and no temporary folder remain."""
    out = tmp_path / "killed"
    proc = subprocess.Popen([sys.executable, "-m", "schedopt", "report", str(PROBLEMS / "paper_two_position.toml"),
                             "--no-design", "--no-simulate", "--out", str(out)], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60.0
    seen = False
    while time.monotonic() < deadline and proc.poll() is None:
        if _leftovers(tmp_path, "killed"):
            seen = True
            proc.send_signal(signal.SIGTERM)
            break
        time.sleep(0.005)
    _, err = proc.communicate(timeout=60)
    assert seen, f"the temporary folder never appeared (exit {proc.returncode}): {err[-1000:]}"
    assert proc.returncode == 128 + signal.SIGTERM, err[-1000:]
    assert "interrupted" in err
    assert os.listdir(tmp_path) == []


def test_exchange_swaps_two_folders_or_leaves_both(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    a.mkdir()
    b.mkdir()
    (a / "from_a").write_text("a")
    (b / "from_b").write_text("b")
    if R._exchange(a, b):
        assert os.listdir(a) == ["from_b"] and os.listdir(b) == ["from_a"]
    else:   # no renameat2 here: nothing moved, the caller falls back to two renames
        assert os.listdir(a) == ["from_a"] and os.listdir(b) == ["from_b"]


# -- angles the reader can use ----------------------------------------------------------------------
def test_attitude_angles_keep_their_arcsec():
    assert R.dms(270.735867) == "270° 44′ 09.12″"
    assert R.dms(-0.2093) == "-0° 12′ 33.48″"
    assert R.dms(0.0) == "0° 00′ 00.00″"
    # Rounding to 0.01 arcsec carries into the minutes and degrees.
    assert R.dms(10.999999999) == "11° 00′ 00.00″"
    assert R.dms(-1e-9) == "0° 00′ 00.00″"
    paper = load_problem(PROBLEMS / "paper_two_position.toml")
    attitude = {k: v for sec in R._summary(paper) if sec["name"] == "attitude" for k, v, _ in sec["rows"]}
    # 270.736 deg (six digits) would be 1.8 arcsec off the 270.735867 deg of the file.
    assert attitude["heading_deg"] == "270.735867 (270° 44′ 09.12″)"
    assert attitude["pitch_deg"] == "-0.2093 (-0° 12′ 33.48″)"
    single = load_problem(PROBLEMS / "paper_single_position.toml")
    diff = {(sec, key): (a, b) for sec, key, a, b, _ in R._differences(single, paper)}
    assert diff[("attitude", "heading_deg")] == ("270.905873 (270° 54′ 21.14″)", "270.735867 (270° 44′ 09.12″)")


def test_monte_carlo_figures_with_a_single_run():
    prob = _short()
    plans = _many_plans(prob, 2)
    sims, rows = _mc_stand_ins(plans, runs=1)
    assert all(r["mc_heading_one_sigma_ci95_arcsec"] is None for r in rows)
    for fig in (F.plot_mc_intervals(rows), F.plot_mc_heading(sims)):
        assert SF.text_overlaps(fig) == []


def test_report_of_an_18_state_problem(tmp_path):
    prob = make_problem(fine=60.0, states="scale_factor", gyro_sf=20.0, accel_sf=20.0)
    rep = R.build_report(prob, tmp_path / "sf", C.standard_plans(prob).plans[:2], simulate=False)
    data = json.loads(rep.results.read_text())
    assert len(data["observability_table"]["states"]) == 18
    assert data["statistics"] is None and "mc_heading_best_plan" not in data["comparison"]["rows"][0]
    assert [f["id"] for f in data["figures"]] == ["timeline", "drift", "observability", "observability_map",
                                                  "heading_sigma"]


def test_validity_warnings_get_a_banner(tmp_path):
    # A 30 deg heading prior and 44 deg of coarse-alignment heading error: outside the linear model.
    from schedopt.problem import load_problem
    mems = load_problem(PROBLEMS / "mems.toml").replace(name="mems_short")
    mems = mems.replace(alignment=mems.alignment.replace(fine_time=60.0))
    plans = C.PlanSet([C.Plan("single", Schedule.from_angles([0.0], [60.0], mems.mechanism), mems, "schedule")])
    rep = R.build_report(mems, tmp_path / "r", plans, simulate=False)
    html = rep.html.read_text()
    assert "Where these numbers cannot be trusted" in html and "heading_free_stage" in html
    codes = {w["code"] for w in rep.data["comparison"]["warnings"]}
    assert "heading_free_stage" in codes
    assert "cannot be trusted" in rep.markdown.read_text()
    # The paper-like short problem is inside the model: no banner.
    quiet = R.build_report(_short(), tmp_path / "q", C.PlanSet(C.standard_plans(_short()).plans[:1]), simulate=False)
    assert "cannot be trusted" not in quiet.html.read_text()


def test_stale_temporary_folders_of_killed_runs_are_removed(tmp_path):
    import subprocess
    import sys
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    stale = tmp_path / f".r.report-tmp-{dead.pid}-0123456789abcdef"
    alive = tmp_path / f".r.report-tmp-{os.getppid()}-fedcba9876543210"
    other = tmp_path / f".other.report-tmp-{dead.pid}-0123456789abcdef"
    for d in (stale, alive, other):
        (d / "figures").mkdir(parents=True)
    R.build_report(_short(), tmp_path / "r", C.PlanSet(C.standard_plans(_short()).plans[:1]), simulate=False)
    assert not stale.exists() and alive.exists() and other.exists()


# -- robustness -----------------------------------------------------------------------
_BOX = """
[uncertainty]
sampling = "latin_hypercube"
samples = 16
seed = 3
[uncertainty.ranges]
"imu.gyro.arw_dpsh" = {min = 0.0005, max = 0.002}
"imu.accel.vrw_ugpshz" = {min = 2, max = 10}
"filter.velocity_noise_mps" = {min = 0.0001, max = 0.001}
"""


def test_report_has_a_robustness_section_with_heat_map_tornado_and_minimum_times(tmp_path):
    from schedopt.problem import loads_problem
    text = (PROBLEMS / "paper_two_position.toml").read_text().replace(
        'kind = "drift"', 'kind = "drift"\nheading_target_arcsec = 120')
    p = loads_problem(text + _BOX, "box.toml")
    rep = R.build_report(p, tmp_path / "r", C.collect_plans(p, design_positions=()), simulate=False)
    rob = rep.data["comparison"]["robustness"]
    assert len(rob["scenarios"]) == 16 and rob["min_time"]["target_arcsec"] == 120
    ids = [f["id"] for f in rep.data["figures"]]
    assert ids[-3:] == ["regret", "tornado", "min_time"]
    md = rep.markdown.read_text()
    assert "Robustness" in md and "matched filter" in md and "| 16 | sample 16 |" in md
    assert "Minimum fine alignment for 120 arcsec" in md and "imu.gyro.arw_dpsh" in md
    page = rep.html.read_text()
    for table in ("robustness-summary", "scenario-table", "min-time-table", "sensitivity-table"):
        assert f'id="{table}"' in page
    assert "worst regret" in page and "DIFFERS" not in page
    # without an uncertainty set, none of it
    plain = R.build_report(load_problem(PROBLEMS / "paper_two_position.toml"), tmp_path / "q",
                           C.collect_plans(load_problem(PROBLEMS / "paper_two_position.toml"), design_positions=()),
                           simulate=False)
    assert "robustness" not in plain.data["comparison"] and "Robustness" not in plain.markdown.read_text()
    off = R.build_report(p, tmp_path / "s", C.collect_plans(p, design_positions=()), simulate=False, robust=False)
    assert "robustness" not in off.data["comparison"]


@pytest.mark.parametrize("n_plans", [1, 3, 12])
def test_robustness_figures_are_legible_for_1_3_and_12_plans(n_plans):
    from schedopt import robust as rb
    from schedopt.problem import loads_problem
    from schedopt.sensitivity import heading_sensitivities
    from schedopt.uncertainty import scenarios
    text = (PROBLEMS / "paper_two_position.toml").read_text()
    p = loads_problem(text[:text.index("[reference]")] + text[text.index("[objective]"):] + _BOX, "box.toml")
    plans = _many_plans(p.replace(alignment=p.alignment.replace(fine_time=60.0)), n_plans)
    sc = scenarios(p)
    table = rb.regret_table(sc, [(q.name, q.source, q.schedule) for q in plans])
    sens = heading_sensitivities(p, plans[0].schedule, check=False).to_dict()
    mt = {"target_arcsec": 200.0, "rule": "worst", "bound_s": 60.0,
          "plans": {q.name: rb.plan_min_time([s.problem for s in sc], q.schedule, 200 * units.ARCSEC, "worst",
                                             60.0, 10.0, 1.0) for q in plans}}
    figs = {"regret": F.plot_regret_heatmap(table), "tornado": F.plot_tornado(sens), "min_time": F.plot_min_time(mt)}
    for name, fig in figs.items():
        assert fig.get_figwidth() == F.WIDTH_IN, name
        assert SF.text_overlaps(fig) == [], name
        assert fig.get_figheight() < 14.0, name
    assert len(figs["regret"].axes[0].get_yticklabels()) == n_plans
    assert "arcsec" in figs["tornado"].axes[0].get_xlabel() and "[s]" in figs["min_time"].axes[0].get_xlabel()


def test_the_report_keeps_the_comparisons_covariance_and_observability(tmp_path, monkeypatch):
    """compare() evaluates each plan once; the report draws its figures from those results
    instead of predicting and analysing every plan again."""
    prob = load_problem(PROBLEMS / "paper_two_position.toml")
    plans = C.standard_plans(prob).plans[:2]
    kept = C.compare(prob, plans, simulate=False)
    for r in kept.results:
        assert r.metrics.covariance is not None and r.metrics.observability is not None

    def again(*args, **kwargs):
        raise AssertionError("the report evaluated a plan again")

    monkeypatch.setattr(R, "predict", again)
    monkeypatch.setattr(R, "analyze", again)
    rep = R.build_report(prob, tmp_path / "kept", plans, simulate=False)
    data = json.loads((tmp_path / "kept" / "results.json").read_text())
    assert sorted(p["name"] for p in data["plans"]) == sorted(p.name for p in plans)
    ranks = {r.plan.name: r.metrics.observability.rank for r in kept.results}
    for plan in data["plans"]:
        assert plan["observability"]["rank"] == ranks[plan["name"]]
    assert rep.html.exists()

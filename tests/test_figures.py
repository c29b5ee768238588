"""Figures render headless to valid PNG files."""

import struct

import numpy as np

import pytest
from numpy.testing import assert_allclose

from conftest import make_problem

from schedopt import covariance as cov
from schedopt import figures
from schedopt import observability as ob
from schedopt.problem import schedule_from_args

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _check_png(path, min_size=(400, 250)):
    data = path.read_bytes()
    assert data[:8] == PNG_MAGIC
    assert data[12:16] == b"IHDR"
    width, height = struct.unpack(">II", data[16:24])
    assert width >= min_size[0] and height >= min_size[1]
    assert len(data) > 10_000  # a plot with content, not an empty canvas
    assert data.rstrip()[-8:-4] == b"IEND"


@pytest.fixture(scope="module")
def results():
    p = make_problem(fine=60.0)
    s1 = schedule_from_args(p, None, [0.0], [60.0])
    s2 = schedule_from_args(p, None, [0.0, 180.0], [26.5, 26.5])
    return p, {"single": (s1, ob.analyze(p, s1, covariance=False)), "0/180": (s2, ob.analyze(p, s2))}


def test_observability_bars(results, tmp_path):
    _, res = results
    fig = figures.plot_observability_bars(res["single"][1])
    assert len(fig.axes) == 12
    figures.save_figure(fig, tmp_path / "bars.png")
    _check_png(tmp_path / "bars.png")
    with pytest.raises(ValueError):
        figures.plot_observability_bars(res["single"][1], ax=fig.axes[:3])


def test_singular_values_and_degrees(results, tmp_path):
    _, res = results
    figures.save_figure(figures.plot_singular_values(res["single"][1]), tmp_path / "sv.png")
    _check_png(tmp_path / "sv.png")
    fig = figures.plot_degrees({k: v[1] for k, v in res.items()})
    figures.save_figure(fig, tmp_path / "deg.png")
    _check_png(tmp_path / "deg.png")
    with pytest.raises(ValueError):
        figures.plot_degrees({"single": res["single"][1]}, kind="covariance_degrees")


def test_heading_sigma(results, tmp_path):
    p, res = results
    hist = {k: cov.predict(p, v[0]) for k, v in res.items()}
    fig = figures.plot_heading_sigma(hist)
    ax = fig.axes[0]
    assert "arcsec" in ax.get_ylabel() and "[s]" in ax.get_xlabel()
    assert len(ax.get_lines()) == 2
    figures.save_figure(fig, tmp_path / "heading.png")
    _check_png(tmp_path / "heading.png")
    assert figures.figure_png(fig)[:8] == PNG_MAGIC


# -- legibility: no two drawn labels overlap -------------------------------------------------------
ARCSEC = 4.84813681109536e-06


def _problem(states):
    """A level problem whose error model has 12, 18 or 30 estimated states."""
    p = make_problem(fine=120.0, states=states, gyro_sf=20.0, accel_sf=20.0)
    if states == "misalignment":
        g = p.imu.gyro.replace(misalignment=np.full(6, 20.0 * ARCSEC))
        a = p.imu.accel.replace(misalignment=np.full(6, 20.0 * ARCSEC))
        p = p.replace(imu=p.imu.replace(gyro=g, accel=a))
    return p


N_STATES = {"basic": 12, "scale_factor": 18, "misalignment": 30}


@pytest.fixture(scope="module")
def analysed():
    """Observability of three plans under each error model."""
    out = {}
    for states in N_STATES:
        p = _problem(states)
        plans = {"0/180": ([0.0, 180.0], [56.0, 56.0]), "0/90/180/270": ([0.0, 90.0, 180.0, 270.0], [27.0] * 4),
                 "a schedule with a rather long name of forty-odd characters": ([0.0], [120.0])}
        out[states] = {k: ob.analyze(p, schedule_from_args(p, None, a, d), fisher=False)
                       for k, (a, d) in plans.items()}
    return out


def test_text_overlaps_finds_overlapping_and_clipped_texts():
    fig = figures._new_figure((3.0, 2.0))
    ax = fig.add_subplot()
    ax.set_xticks([0.0, 1.0], ["left", "right"])
    assert figures.text_overlaps(fig) == []
    ax.text(0.5, 0.5, "one", transform=ax.transAxes)
    ax.text(0.5, 0.5, "two", transform=ax.transAxes)
    ax.text(1.5, 0.5, "far outside", transform=ax.transAxes)
    assert sorted(figures.text_overlaps(fig)) == [("far outside", "<figure edge>"), ("one", "two")]
    # Tick labels of ticks outside the view limits are not drawn and do not count.
    ax2 = fig.add_subplot(2, 1, 2)
    ax2.set_xticks([0.0, 0.001, 1.0], ["x", "crowded", "y"])
    ax2.set_xlim(0.5, 1.0)
    assert ("x", "crowded") not in figures.text_overlaps(fig)


@pytest.mark.parametrize("states", list(N_STATES))
@pytest.mark.parametrize("width", [6.5, 9.2])
def test_observability_bars_keep_their_labels_apart(analysed, states, width):
    res = analysed[states]["0/180"]
    assert res.n_states == N_STATES[states]
    fig = figures.observability_bar_figure(res, width_in=width)
    assert len(fig.axes) == res.n_states
    assert figures.text_overlaps(fig) == []
    labels = [t.get_text() for t in fig.axes[0].get_xticklabels()]
    named = labels == [figures._label(s) for s in res.states]
    grouped = labels == [figures._GROUP_SYMBOLS[g] for g, _, _ in figures._groups(res.states)]
    assert named or grouped
    # Twelve states: every bar named, as in the paper; 18 or 30 on a 6.5 in page: one
    # symbol per state group, the dominant state in every title.
    assert named if states == "basic" else (grouped or width > 6.5)
    for ax, dom in zip(fig.axes, res.dominant_state):
        assert figures._label(dom) in ax.get_title()
    # Only the first column carries the y axis labels.
    assert sum(bool(ax.get_ylabel()) for ax in fig.axes) == int(np.ceil(res.n_states / _columns(fig)))


def _columns(fig):
    return len({round(ax.get_position().x0, 6) for ax in fig.axes})


@pytest.mark.parametrize("states", list(N_STATES))
@pytest.mark.parametrize("n_plans", [1, 3, 12])
def test_observability_map_is_legible(analysed, states, n_plans):
    base = list(analysed[states].items())
    results = {f"{name} #{k}" if n_plans > 3 else name: r
               for k, (name, r) in ((k, base[k % 3]) for k in range(n_plans))}
    fig = figures.plot_observability_map(results, width_in=6.5)
    assert figures.text_overlaps(fig) == []
    heat = [ax for ax in fig.axes if ax.get_images()]
    assert len(heat) == 2 and len(fig.axes) == 4   # two maps, two colour bars
    assert all(ax.get_title(loc="left") for ax in heat)
    assert [t.get_text() for t in heat[0].get_xticklabels()] == [figures._label(s) for s in base[0][1].states]
    assert len(heat[0].get_yticklabels()) == n_plans


def test_observability_table_known_values(analysed):
    res = analysed["basic"]
    tab = figures.observability_table(res)
    assert tab["states"] == list(res["0/180"].states)
    for i, r in enumerate(res.values()):
        assert_allclose(tab["degree"][i], r.degrees, rtol=0, atol=0)
        assert_allclose(tab["sigma_ratio"][i] ** 2 + r.covariance_degrees, 1.0, rtol=0, atol=1e-15)
    # A 12-state plan beside 30-state ones: the states it does not estimate are NaN.
    mixed = {"basic": res["0/180"], "misalignment": analysed["misalignment"]["0/180"]}
    tab = figures.observability_table(mixed)
    assert len(tab["states"]) == 30 and tab["states"][:12] == list(res["0/180"].states)
    assert np.all(np.isnan(tab["degree"][0, 12:])) and np.all(np.isfinite(tab["degree"][1]))
    fig = figures.plot_observability_map(mixed, width_in=6.5)
    assert figures.text_overlaps(fig) == []


def test_heading_sigma_curves_stay_distinct_for_twelve_plans(results):
    p, res = results
    s = res["0/180"][0]
    h = cov.predict(p, s)
    fig = figures.plot_heading_sigma({f"plan {k}": h for k in range(12)})
    styles = {(line.get_color(), line.get_linestyle()) for line in fig.axes[0].get_lines()}
    assert len(styles) == 12


def test_long_names_are_shortened_to_fit():
    name = "paper_single_position: single position"
    short = figures.fit_text(name, 100.0, 9)
    assert figures.text_size_pt(short, 9)[0] <= 100.0 < figures.text_size_pt(name, 9)[0]
    assert short.startswith("paper_") and short.endswith("position") and "..." in short
    assert figures.fit_text("0/180", 100.0, 9) == "0/180"
    # A dollar sign is text, not mathtext.
    assert figures.fit_text("cost $5", 100.0, 9) == r"cost \$5"

"""Figures render headless to valid PNG files."""

import struct

import pytest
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

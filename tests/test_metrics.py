"""metrics.evaluate: keys, JSON, and values against the analysis modules and known answers."""

import json

import pytest
from conftest import make_problem
from numpy.testing import assert_allclose

from schedopt import covariance as cov
from schedopt import units
from schedopt.metrics import evaluate, state_unit
from schedopt.problem import schedule_from_args

KEYS = {"horizontal_drift_residual", "predicted_sigma_arcsec", "predicted_state_sigma", "observability_rank",
        "stripped_rank", "n_states", "min_observability_degree", "weakest_state", "min_covariance_degree",
        "fisher_logdet", "rotation_s", "total_s", "states", "not_estimated", "practically_unobservable",
        "warnings"}


def test_single_position():
    p = make_problem()
    sched = schedule_from_args(p, None, [0.0], [240.0])
    m = json.loads(json.dumps(evaluate(p, sched), allow_nan=False))
    assert set(m) == KEYS
    assert_allclose(m["horizontal_drift_residual"], 1.0, rtol=1e-12, atol=0)
    assert (m["observability_rank"], m["n_states"]) == (9, 12)
    assert m["min_observability_degree"] < 1e-15 and m["weakest_state"] in ("nabla_x", "nabla_y", "eps_x")
    ref = cov.predict(p, sched).attitude_sigma[-1] / units.ARCSEC
    assert_allclose([m["predicted_sigma_arcsec"][k] for k in ("pitch", "roll", "heading")], ref, rtol=1e-12, atol=0)
    assert (m["rotation_s"], m["total_s"]) == (0.0, 240.0)
    assert m["warnings"] == [] and m["not_estimated"] == []
    # One level position learns nothing about the east drift (the heading error absorbs it).
    assert "eps_x" in m["practically_unobservable"]


@pytest.mark.parametrize("ideal", [True, False])
def test_two_positions(ideal):
    p = make_problem()
    sched = schedule_from_args(p, None, [0.0, 180.0], [116.5, 116.5], ideal_rotations=ideal)
    m = evaluate(p, sched)
    assert m["observability_rank"] == 12 and 0.0 < m["min_observability_degree"] <= 1.0
    assert m["weakest_state"] == "eps_z"  # the rotation axis is never modulated
    rot = 0.0 if ideal else 7.0  # 180 deg at 30 deg/s, 30 deg/s^2
    assert_allclose(m["rotation_s"], rot, rtol=0, atol=1e-12)
    assert_allclose(m["total_s"], 233.0 + rot, rtol=0, atol=1e-12)
    if ideal:
        # Equal dwells at 0 and 180 deg cancel the horizontal drift exactly.
        assert m["horizontal_drift_residual"] < 1e-12
    else:
        assert 0.0 < m["horizontal_drift_residual"] < 0.05


def test_scale_factor_states():
    p = make_problem(gyro_sf=10.0, accel_sf=10.0)
    sched = schedule_from_args(p, None, [0.0, 180.0], [116.5, 116.5])
    m = evaluate(p, sched, "scale_factor")
    assert m["n_states"] == 18 and m["states"] == "scale_factor" and len(m["predicted_state_sigma"]) == 18


def test_state_units():
    assert state_unit("phi_U") == (units.ARCSEC, "arcsec")
    assert state_unit("eps_x") == (units.DPH, "deg/h")
    assert state_unit("nabla_z") == (units.UG, "ug")
    assert state_unit("kg_y")[1] == "ppm" and state_unit("dV_E") == (1.0, "m/s")
    with pytest.raises(KeyError):
        state_unit("bogus_x")


@pytest.mark.parametrize("name", ["mems.toml", "mems_north_finder.toml", "tactical_fog_indexing.toml"])
def test_every_state_of_the_shipped_problems_has_a_unit(name, capsys):
    """Gauss-Markov bias states (bg_*, ba_*) too: the observability command prints every state."""
    from conftest import PROBLEMS
    from schedopt.cli import main
    from schedopt.errormodel import constants
    from schedopt.problem import load_problem
    problem = load_problem(PROBLEMS / name)
    states = constants(problem).states
    assert any(s.startswith("bg_") for s in states)
    for state in states:
        state_unit(state)
    assert main(["observability", str(PROBLEMS / name), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert json.dumps(out, allow_nan=False)


def test_metrics_keep_their_analyses():
    import json
    import pickle

    from schedopt import covariance
    from schedopt.metrics import Metrics, evaluate
    from schedopt.problem import load_problem, reference_schedule
    from conftest import PROBLEMS
    p = load_problem(PROBLEMS / "paper_two_position.toml")
    s = reference_schedule(p)
    m = evaluate(p, s)
    assert isinstance(m, Metrics) and json.loads(json.dumps(m)) == m.to_dict()
    # The figures are the kept analyses' own values.
    hist = covariance.predict(p, s)
    assert_allclose(m.covariance.attitude_sigma, hist.attitude_sigma, rtol=1e-12)
    assert m["predicted_sigma_arcsec"]["heading"] == pytest.approx(m.covariance.attitude_sigma[-1, 2] / units.ARCSEC,
                                                                    rel=1e-10)
    assert m["observability_rank"] == m.observability.rank and m.drift_matrix.shape == (3, 3)
    # Pickled (to worker processes) as the figures alone.
    back = pickle.loads(pickle.dumps(m))
    assert back == m and back.covariance is None


def test_one_discretisation_serves_the_final_covariance_and_fisher_information(monkeypatch):
    """evaluate discretises the schedule once, giving each run of identical measurement
    intervals once (covariance.final_intervals); its figures are bit for bit those of a
    final-only prediction and an observability analysis that each discretise on their
    own, and agree with the prediction at every measurement to rounding."""
    import numpy as np

    from schedopt import observability
    from schedopt.problem import load_problem, reference_schedule
    from conftest import PROBLEMS
    for name in ("paper_two_position.toml", "psins_matched.toml", "mems_north_finder.toml"):
        p = load_problem(PROBLEMS / name)
        s = reference_schedule(p)
        alone_hist = cov.predict(p, s, final_only=True)
        alone_obs = observability.analyze(p, s, history=alone_hist)
        made = []
        real = cov.final_intervals

        def counted(*a, **k):
            made.append(a[:2])
            return real(*a, **k)
        monkeypatch.setattr(cov, "final_intervals", counted)
        m = evaluate(p, s)
        monkeypatch.undo()
        assert len(made) == 1
        assert m["predicted_sigma_arcsec"]["heading"] == alone_hist.attitude_sigma[-1, 2] / units.ARCSEC
        assert np.array_equal(m.observability.fisher.matrix, alone_obs.fisher.matrix)
        assert m["fisher_logdet"] == float(alone_obs.fisher.logdet)
        # The history at every measurement, made when asked for, ends where the figures do.
        full = cov.predict(p, s)
        assert np.array_equal(m.covariance.covariance, full.covariance)
        assert_allclose(m["predicted_sigma_arcsec"]["heading"], full.attitude_sigma[-1, 2] / units.ARCSEC,
                        rtol=1e-10, atol=0)
        every = observability.analyze(p, s, history=full, steps=cov.measurement_intervals(p, s))
        assert_allclose(m["fisher_logdet"], every.fisher.logdet, rtol=1e-8, atol=0)
        assert m.observability.fisher.gramian_rank == every.fisher.gramian_rank
    with pytest.raises(ValueError, match="final_only"):
        cov.predict(p, s, final_only=True, steps=cov.measurement_intervals(p, s))

"""The simulated world apart from the filter: truth sections, one-IMU statistics, Gauss-Markov
states, the heading-free first stage, and an independent peer's Monte Carlo."""

import json

import numpy as np
import pytest
from numpy.testing import assert_allclose

from schedopt import units, validity
from schedopt.compare import equal_dwell_schedule
from schedopt.problem import load_problem, loads_problem, reference_schedule, schedule_from_args
from schedopt.sim import SimulationResult, simulate

from conftest import FULL, PROBLEMS, make_problem

#: The PSINS toolbox's own Monte Carlo heading RMS on the PSINS-matched case (the peer's
#: figures, from its alignvn run under GNU Octave): one position over 30 runs, 0/180 deg
#: pooled over 160 runs.
PSINS_SINGLE_RMS = 102.2
PSINS_TWO_POSITION_RMS = 48.5


@pytest.mark.slow
@pytest.mark.parametrize("plan,peer", [("single", PSINS_SINGLE_RMS), ("0/180", PSINS_TWO_POSITION_RMS)])
def test_psins_matched_case_agrees_with_the_peer(plan, peer):
    p = load_problem(PROBLEMS / "psins_matched.toml")
    s = reference_schedule(p) if plan == "0/180" else schedule_from_args(p, None, [0.0], [240.0])
    runs = 4000 if FULL else 1500
    r = simulate(p, s, runs=runs, seed=7, initial="sampled", workers=2, progress=False)
    rms = np.sqrt(np.mean(r.errors[:, 2] ** 2)) / units.ARCSEC
    assert abs(rms / peer - 1.0) <= 0.15, rms
    # A quiet base, a filter that assumes 7.07 mm/s per update: the Monte Carlo sits below
    # the prediction, and the output says the worlds differ. The predictions agree with the
    # peer's (93.10 / 67.22 arcsec) to the difference of the turn profiles (PSINS smooths a
    # constant-rate ramp, here a trapezoid of the same 18 s).
    pred = r.predicted_sigma[2] / units.ARCSEC
    assert_allclose(pred, 93.10 if plan == "single" else 67.22, rtol=2e-3, atol=0)
    assert rms < pred and r.world["differs"] and "quiet base" in r.world["differences"][0]


def test_fixed_errors_separate_the_offset_from_the_scatter():
    p = load_problem(PROBLEMS / "paper_single_position.toml")
    s = reference_schedule(p)
    r = simulate(p, s, runs=24, seed=3, fixed_errors=True, progress=False)
    # One IMU: every run has the same constant errors, only the noise differs.
    for k in ("gyro_bias", "accel_bias"):
        assert np.all(r.truth[k] == r.truth[k][0])
    h = r.errors[:, 2]
    st = r.to_dict()["heading_error_arcsec"]
    # The offset is the unit's east drift over the horizontal Earth rate, -eps_E / (W cos L),
    # give or take the accelerometer term nabla_E tan L / g: one position cannot separate the
    # drift from the heading (phi_E' = -W cos L phi_U - eps_E stays zero).
    eps_n = p.attitude.mat_nb @ r.truth["gyro_bias"][0]
    nab_n = p.attitude.mat_nb @ r.truth["accel_bias"][0]
    expect = -eps_n[0] / (np.linalg.norm(p.site.rate_n[:2])) / units.ARCSEC
    accel = abs(nab_n[0]) * np.tan(p.site.latitude) / p.site.gravity / units.ARCSEC
    assert abs(st["mean"] - expect) < accel + 3 * st["std"] / np.sqrt(24) + 1.0
    # The scatter is the noise part only, well below the 1-sigma that includes the bias.
    assert st["std"] < 0.6 * r.predicted_sigma[2] / units.ARCSEC
    assert validity.consistency(r) == []          # one unit's errors are no sample of the prior
    free = simulate(p, s, runs=24, seed=3, progress=False)
    assert not np.all(free.truth["gyro_bias"] == free.truth["gyro_bias"][0])


def _gm(markov):
    return loads_problem(f"""
[site]
latitude_deg = 40.0
[imu.gyro]
bias_dph = 0.2
arw_dpsh = 0.01
bias_instability_dph = 0.3
bias_instability_tau_s = 120.0
[imu.accel]
bias_ug = 100.0
vrw_ugpshz = 20.0
bias_instability_ug = 80.0
bias_instability_tau_s = 120.0
[alignment]
fine_s = 300.0
[filter]
velocity_noise_mps = 0.001
initial_heading_sigma_deg = 2.0
markov_states = {'true' if markov else 'false'}
first_stage = "coarse"
[reference]
angles_deg = [0, 90, 180, 270]
dwells_s = [67.5, 67.5, 67.5, 67.5]
""", "gm.toml")


def test_gauss_markov_states_make_the_filter_consistent():
    runs = 400 if FULL else 200
    matched = _gm(True)
    r = simulate(matched, reference_schedule(matched), runs=runs, seed=2, initial="sampled", progress=False)
    groups = r.nees["groups"]
    assert {"velocity", "attitude", "drift", "bias", "markov"} <= set(groups)
    # 99.9 % bounds: five groups tested at once.
    from scipy.stats import chi2
    for g, v in groups.items():
        lo, hi = chi2.ppf([0.0005, 0.9995], v["dof"] * runs) / runs
        assert lo <= v["mean"] <= hi, (g, v["mean"], lo, hi)
    ratio = np.sqrt(np.mean(r.errors[:, 2] ** 2)) / r.predicted_sigma[2]
    assert 0.85 < ratio < 1.15
    # The same world with a filter that has no Gauss-Markov states: reported, never consistent.
    blind = _gm(False)
    codes = {w["code"] for w in validity.check(blind)}
    assert "unmodelled_truth" in codes
    q = simulate(blind, reference_schedule(blind), runs=runs, seed=2, initial="sampled", progress=False)
    assert not q.nees["consistent"]
    assert any(w["code"] == "nees_inconsistent" for w in validity.consistency(q))


NORTH_FINDER = """
[site]
latitude_deg = 30.0
[imu]
sample_rate_hz = 100.0
[imu.gyro]
bias_dph = 5.0
arw_dpsh = 0.1
bias_instability_dph = 1.0
bias_instability_tau_s = 300.0
[imu.accel]
bias_ug = 500.0
vrw_ugpshz = 50.0
[attitude]
pitch_deg = 0.5
roll_deg = -0.3
heading_deg = {heading}
[alignment]
coarse_s = 60.0
fine_s = 900.0
[filter]
velocity_noise_mps = 0.001
initial_level_sigma_arcsec = 600.0
initial_heading_sigma_deg = 30.0
markov_states = true
[mechanism]
max_rate_dps = 60.0
max_accel_dps2 = 120.0
"""


@pytest.mark.slow
@pytest.mark.parametrize("heading", [75.0, 181.0])
def test_heading_free_stage_converges_from_any_heading(heading):
    # A 5 deg/h MEMS gyro leaves coarse alignment with tens of degrees of heading error;
    # the heading-free stage takes over, hands over to the linear filter, and the result
    # matches the filter's prediction.
    p = loads_problem(NORTH_FINDER.format(heading=heading), "nf.toml")
    assert validity.needs_heading_free(p)
    s = equal_dwell_schedule(p, np.radians([0.0, 90.0, 180.0, 270.0]), ["z"] * 4)
    runs = 400 if FULL else 150
    r = simulate(p, s, runs=runs, seed=4, progress=False)
    assert r.first_stage["mode"] == "heading_free" and r.first_stage["handover_s"] is not None
    assert r.converged
    rms = np.sqrt(np.mean(r.errors[:, 2] ** 2))
    assert 0.85 < rms / r.predicted_sigma[2] < 1.15, (rms / units.DEG, r.predicted_sigma[2] / units.DEG)
    assert np.max(np.abs(r.errors[:, 2])) < 10 * units.DEG      # no run is left tens of degrees off
    from scipy.stats import chi2
    for g, v in r.nees["groups"].items():
        lo, hi = chi2.ppf([0.0005, 0.9995], v["dof"] * runs) / runs
        assert lo <= v["mean"] <= hi, (g, v["mean"], lo, hi)


def test_an_unpredictable_alignment_says_so():
    # One position: the east drift and the heading cannot be told apart, and a 5 deg/h gyro
    # leaves about 20 deg: no linear model describes that, and the output says so.
    p = loads_problem(NORTH_FINDER.format(heading=10.0).replace("fine_s = 900.0", "fine_s = 120.0"), "nf.toml")
    s = schedule_from_args(p, None, [0.0], [120.0])
    r = simulate(p, s, runs=8, seed=1, progress=False)
    d = r.to_dict()
    assert not r.converged and d["converged"] is False
    assert d["predicted_sigma_arcsec"]["heading"] is None and "no prediction" in d["predicted_note"]
    assert d["first_stage"]["handover_s"] is None and d["first_stage"]["stage_heading_sigma_deg"] > 10.0
    # Written and read back, the result still says it did not converge and writes the same JSON.
    back = SimulationResult.from_dict(json.loads(json.dumps(r.to_dict(per_run=True))))
    assert not back.converged and set(back.first_stage) == set(r.first_stage)
    assert back.first_stage["stage_heading_sigma_rad"] == pytest.approx(r.first_stage["stage_heading_sigma_rad"],
                                                                         rel=1e-14)
    assert json.dumps(back.to_dict(), allow_nan=False) == json.dumps(d, allow_nan=False)


def test_white_measurement_disturbance_of_its_own():
    p = make_problem(fine=60.0)
    loud = loads_problem((PROBLEMS / "paper_two_position.toml").read_text() +
                         '[truth]\nmeasurement = "white"\nmeasurement_noise_mps = 0.01\n', "w.toml")
    s = reference_schedule(loud)
    r = simulate(loud, s, runs=60, seed=5, progress=False)
    assert r.world["differs"] and any("0.01 m/s" in a for a in r.assumptions)
    # Far more measurement noise than the filter assumes: the velocity errors refute it.
    assert not r.nees["groups"]["velocity"]["consistent"]
    assert p.truth is None


SHIPPED = sorted(PROBLEMS.glob("*.toml"))


@pytest.mark.slow
@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.stem)
def test_every_shipped_problem_passes_its_own_monte_carlo_check(path):
    # From coarse alignment (or the heading-free stage where the problem needs it): the Monte
    # Carlo heading sigma over the predicted one within 1.00 +- 0.15, and every NEES group
    # inside 99.9 % bounds, wherever the simulated world is the filter's model.
    p = load_problem(path)
    if p.world_differs:
        pytest.skip(f"{path.stem} simulates a world apart from its filter on purpose (tested against its peer)")
    s = reference_schedule(p)
    runs = 1000 if FULL else 300
    r = simulate(p, s, runs=runs, seed=21, workers=2, progress=False)
    assert r.converged
    ratio = np.sqrt(np.mean(r.errors[:, 2] ** 2)) / r.predicted_sigma[2]
    assert 0.85 <= ratio <= 1.15, ratio
    from scipy.stats import chi2
    for g, v in r.nees["groups"].items():
        lo, hi = chi2.ppf([0.0005, 0.9995], v["dof"] * runs) / runs
        assert lo <= v["mean"] <= hi, (g, v["mean"], lo, hi)


def test_a_mismatched_world_is_never_reported_consistent(capsys):
    from schedopt.cli import main
    text = (PROBLEMS / "paper_two_position.toml").read_text() + (
        "\n[truth.sway]\namplitude_deg = [0.02, 0.02, 0.01]\nperiod_s = [6.0, 8.0, 11.0]\n")
    import tempfile
    with tempfile.TemporaryDirectory() as td:
        f = f"{td}/sway.toml"
        with open(f, "w") as fh:
            fh.write(text)
        code = main(["simulate", f, "--runs", "40"])
        out = capsys.readouterr().out
        assert code == 0
        assert "the simulated world differs from the filter's model: angular sway" in out
        assert ": consistent" not in out and "[world_differs]" in out
        code = main(["simulate", f, "--runs", "40", "--json"])
        import json
        d = json.loads(capsys.readouterr().out)
        assert d["world"]["differs"] and d["nees"]["filter_matches_world"] is False
        assert any(w["code"] == "world_differs" for w in d["warnings"])
    # An unmodelled Gauss-Markov bias in a world without a [truth] section: flagged the same way.
    blind = _gm(False)
    r = simulate(blind, reference_schedule(blind), runs=20, seed=1, initial="sampled", progress=False)
    assert r.to_dict()["nees"]["filter_matches_world"] is False and r.world["unmodelled"]

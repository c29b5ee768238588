import copy
import tomllib

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose

from schedopt import units
from schedopt.equivalent import drift_summary
from schedopt.problem import (SCHEMA, ProblemError, describe, load_problem, loads_problem, parse_problem,
                              reference_schedule, schedule_from_args)

from conftest import PROBLEMS, make_problem

SHIPPED = sorted(PROBLEMS.glob("*.toml"))


def test_required_problem_files_are_shipped():
    names = {p.stem for p in SHIPPED}
    for n in ("paper_two_position", "paper_single_position", "three_position_single_axis",
              "three_position_dual_axis", "tactical_fog", "mems"):
        assert n in names


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.stem)
def test_shipped_problems_parse_and_describe(path):
    p = load_problem(path)
    assert p.source == str(path)
    d = describe(p)
    assert d["site"][0][0] == "latitude_deg"
    sched = reference_schedule(p)
    assert sched is not None and sched.total <= p.alignment.fine_time + 1e-9


def test_paper_problem_values_in_si(paper_problem):
    p = paper_problem
    assert_allclose(p.site.latitude, 34.2 * units.DEG, rtol=1e-15)
    assert_allclose(p.imu.gyro.bias, 0.005 * units.DPH, rtol=1e-15)
    # 3e-5 g with g = 9.8 m/s^2, as the paper states it.
    assert_allclose(p.imu.accel.bias, 3e-5 * 9.8, rtol=2e-4)
    assert p.alignment.coarse_time == 60.0 and p.alignment.fine_time == 240.0
    sched = reference_schedule(p)
    assert_allclose(sched.angles, [0, np.pi], rtol=0, atol=0)
    assert_allclose(sched.total, 240.0, rtol=1e-12)


def _raises(text, key_part):
    with pytest.raises(ProblemError) as e:
        loads_problem(text, "bad.toml")
    msg = str(e.value)
    assert msg.startswith("bad.toml: ")
    assert key_part in msg, msg
    return msg


BASE = """
[site]
latitude_deg = 34.2
[imu.gyro]
bias_dph = 0.005
[imu.accel]
bias_ug = 30
"""


def test_minimal_problem_has_defaults():
    p = loads_problem(BASE)
    assert p.family.positions == 2 and p.mechanism.axes == ("z",)
    assert p.reference is None


@pytest.mark.parametrize("text,key", [
    (BASE.replace("34.2", "90.0"), "site.latitude_deg"),
    (BASE.replace("34.2", "-95"), "site.latitude_deg"),
    (BASE.replace("34.2", '"north"'), "site.latitude_deg"),
    (BASE + "[alignment]\nfine_s = 0\n", "alignment.fine_s"),
    (BASE + "[alignment]\ncoarse_s = -5\n", "alignment.coarse_s"),
    (BASE + "[alignment]\nfine_time = 5\n", "alignment.fine_time"),
    (BASE + "[sitee]\nx = 1\n", "sitee"),
    (BASE.replace("bias_dph = 0.005", "bias_dph = [1, 2]"), "imu.gyro.bias_dph"),
    (BASE.replace("bias_dph = 0.005", "bias_dph = -1"), "imu.gyro.bias_dph"),
    (BASE.replace("bias_dph = 0.005", "drift = 1"), "imu.gyro.drift"),
    (BASE.replace("bias_ug = 30", ""), "imu.accel.bias_ug"),
    (BASE + "[mechanism]\naxes = [\"w\"]\n", "mechanism.axes"),
    (BASE + "[mechanism]\nmax_rate_dps = 0\n", "mechanism.max_rate_dps"),
    (BASE + "[family]\npositions = 2.5\n", "family.positions"),
    (BASE + "[family]\npositions = 0\n", "family.positions"),
    (BASE + "[family]\naxes = [\"x\"]\n", "family.axes"),
    (BASE + "[objective]\nkind = \"best\"\n", "objective.kind"),
    (BASE + "[objective]\nweights = {speed = 1}\n", "objective.weights.speed"),
    (BASE + "[filter]\nstates = \"all\"\n", "filter.states"),
    (BASE + "[reference]\nangles_deg = [0, 180]\ndwells_s = [100]\n", "reference.dwells_s"),
    (BASE + "[reference]\nangles_deg = [0, 180]\ndwells_s = [100, -1]\n", "reference.dwells_s"),
    (BASE + "[reference]\nangles_deg = [0, 180]\ndwells_s = [120, 120]\n", "reference.dwells_s"),
    (BASE + "[reference]\nangles_deg = [0, 720]\ndwells_s = [10, 10]\n", "reference.angles_deg"),
    (BASE + "[reference]\nangles_deg = [0, 90]\ndwells_s = [10, 10]\naxes = [\"z\", \"x\"]\n", "reference.axes"),
    ("site = 3\n", "site"),
    ("[site\nlatitude_deg=1", "(syntax)"),
])
def test_bad_input_names_file_and_key(text, key):
    _raises(text, key)


def test_unreachable_dwells_message_says_why():
    # 0 -> 180 deg at 10 deg/s, 10 deg/s^2 takes 19 s: 120 + 120 + 19 > 240.
    msg = _raises(BASE + "[reference]\nangles_deg = [0, 180]\ndwells_s = [120, 120]\n", "reference.dwells_s")
    assert "19" in msg and "240" in msg and "allowed" in msg


def test_missing_file_is_a_problem_error(tmp_path):
    with pytest.raises(ProblemError, match="cannot read"):
        load_problem(tmp_path / "nope.toml")


def test_schedule_from_args_priority_and_errors(paper_problem, tmp_path):
    s = schedule_from_args(paper_problem, angles_deg=[0, 90], dwells_s=[100, 100], ideal_rotations=True)
    assert_allclose(s.angles, [0, np.pi / 2], rtol=1e-15)
    assert s.rotation_time == 0.0
    f = tmp_path / "s.json"
    s.save(f)
    s2 = schedule_from_args(paper_problem, schedule_path=str(f), ideal_rotations=True)
    assert s2 == s
    s3 = schedule_from_args(paper_problem)
    assert s3 == reference_schedule(paper_problem)
    with pytest.raises(ProblemError, match="--dwells"):
        schedule_from_args(paper_problem, angles_deg=[0, 90], dwells_s=[100])
    with pytest.raises(ProblemError, match="--dwells"):
        schedule_from_args(paper_problem, angles_deg=[0, 90], dwells_s=[100, 0])
    with pytest.raises(ProblemError, match="axis"):
        schedule_from_args(paper_problem, angles_deg=[0, 90], dwells_s=[1, 1], axes=["z", "x"])
    with pytest.raises(ProblemError, match="reference"):
        schedule_from_args(make_problem())


# ---- property-based: malformed problems always end in ProblemError ----------

_VALID = tomllib.loads((PROBLEMS / "three_position_dual_axis.toml").read_text())

_junk = st.one_of(
    st.none(), st.booleans(), st.integers(min_value=-10**30, max_value=10**30),
    st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=8),
    st.lists(st.one_of(st.floats(allow_nan=True), st.integers(-10**6, 10**6), st.text(max_size=3)), max_size=7),
    st.dictionaries(st.text(max_size=5), st.integers(), max_size=3),
)


def _paths(d, prefix=()):
    for k, v in d.items():
        yield prefix + (k,)
        if isinstance(v, dict):
            yield from _paths(v, prefix + (k,))


_ALL_PATHS = list(_paths(_VALID))


@st.composite
def _mutated(draw):
    data = copy.deepcopy(_VALID)
    for _ in range(draw(st.integers(1, 4))):
        op = draw(st.sampled_from(["replace", "delete", "add", "scale"]))
        path = draw(st.sampled_from(_ALL_PATHS))
        node = data
        try:
            for k in path[:-1]:
                node = node[k]
        except (KeyError, TypeError):
            continue
        if not isinstance(node, dict):
            continue
        last = path[-1]
        if op == "replace":
            node[last] = draw(_junk)
        elif op == "delete":
            node.pop(last, None)
        elif op == "add":
            node[draw(st.text(min_size=1, max_size=6))] = draw(_junk)
        elif op == "scale" and isinstance(node.get(last), (int, float)) and not isinstance(node.get(last), bool):
            node[last] = node[last] * draw(st.sampled_from([-1, 0, 1e6, -1e6, 1e300]))
    return data


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(_mutated())
def test_malformed_problems_end_in_clear_error(data):
    try:
        p = parse_problem(data, "fuzz.toml")
    except ProblemError as e:
        assert str(e).startswith("fuzz.toml: ")
        assert e.key
        return
    # Accepted input must be a coherent problem that the drift model can evaluate.
    assert abs(p.site.latitude) < np.pi / 2
    assert p.alignment.fine_time > 0
    sched = reference_schedule(p)
    if sched is not None:
        out = drift_summary(sched, p)
        assert 0.0 <= out["horizontal_drift_residual"] <= 1.0 + 1e-12


@settings(max_examples=150, deadline=None)
@given(st.text(max_size=200))
def test_arbitrary_text_ends_in_clear_error(text):
    try:
        loads_problem(text, "t.toml")
    except ProblemError:
        pass


def test_schema_lists_every_table():
    assert {"site", "imu", "imu.gyro", "imu.accel", "attitude", "alignment", "filter", "mechanism",
            "family", "reference", "objective", "solver"} <= set(SCHEMA)


def test_schedule_file_keeps_its_own_mechanism(paper_problem, tmp_path):
    # A schedule written for instantaneous rotations keeps its total when read back
    # for a problem with a real turntable; --ideal-rotations forces instantaneous ones.
    from schedopt.problem import load_schedule_file
    ideal = schedule_from_args(paper_problem, angles_deg=[0, 180], dwells_s=[120, 120], ideal_rotations=True)
    f = tmp_path / "ideal.json"
    ideal.save(f)
    back = load_schedule_file(paper_problem, f)
    assert back == ideal and back.total == 240.0
    real = schedule_from_args(paper_problem, angles_deg=[0, 180], dwells_s=[116.5, 116.5])
    g = tmp_path / "real.json"
    real.save(g)
    assert load_schedule_file(paper_problem, g).rotation_time == 7.0
    assert load_schedule_file(paper_problem, g, ideal_rotations=True).rotation_time == 0.0
    # A file without a stored mechanism takes the problem's.
    import json
    d = json.loads(g.read_text())
    del d["mechanism"]
    g.write_text(json.dumps(d))
    assert load_schedule_file(paper_problem, g).mechanism == paper_problem.mechanism
    # An axis the problem's mechanism lacks is refused, naming the file and key.
    d["positions"][1]["axis"] = "x"
    d["mechanism"] = {"axes": ["z", "x"], "ideal": True}
    g.write_text(json.dumps(d))
    with pytest.raises(ProblemError, match=r"real.json: positions\[1\].axis"):
        load_schedule_file(paper_problem, g)


def test_command_line_schedule_must_fit_the_fine_alignment(paper_problem, tmp_path):
    # 1e9 s of dwell is not a 240 s fine alignment: refused before any computation.
    with pytest.raises(ProblemError, match=r"command line: --dwells: the schedule needs 1e\+09 s"):
        schedule_from_args(paper_problem, angles_deg=[0, 90], dwells_s=[1e9, 1])
    # Angles outside the design family's bounds may still be evaluated.
    s = schedule_from_args(paper_problem, angles_deg=[0, 450], dwells_s=[100, 100], ideal_rotations=True)
    assert s.total == 200.0
    long = schedule_from_args(make_problem(fine=1000.0), angles_deg=[0, 180], dwells_s=[400, 400])
    f = tmp_path / "long.json"
    long.save(f)
    with pytest.raises(ProblemError, match=r"long.json: dwell_s: the schedule needs 807 s"):
        schedule_from_args(paper_problem, schedule_path=str(f))
    with pytest.raises(ProblemError, match=r"nope.json: \(file\): cannot read"):
        schedule_from_args(paper_problem, schedule_path=str(tmp_path / "nope.json"))


@pytest.mark.parametrize("text,key", [
    (BASE + "[alignment]\nfine_s = 1e6\n", "alignment.fine_s"),
    (BASE + "[imu]\nsample_rate_hz = 1e6\n", "imu.sample_rate_hz"),
    (BASE + "[imu]\nsample_rate_hz = 10\n[filter]\nmeasurement_rate_hz = 20\n", "filter.measurement_rate_hz"),
])
def test_sizes_beyond_an_alignment_are_refused(text, key):
    _raises(text, key)


def test_assumed_values_are_named_with_their_values():
    """[problem] assumed marks the values the problem's source does not give; outputs name them."""
    from schedopt.problem import assumed_values, format_assumed
    p = load_problem(PROBLEMS / "paper_two_position.toml")
    items = {a["key"]: a for a in assumed_values(p)}
    assert items["imu.gyro.arw_dpsh"] == {"key": "imu.gyro.arw_dpsh", "value": pytest.approx(0.0005, rel=1e-12),
                                          "unit": "deg/sqrt(h)"}
    assert items["filter.velocity_noise_mps"]["value"] == pytest.approx(1e-4, rel=1e-12)
    assert "imu.gyro.bias_dph" not in items                   # the paper gives the drift
    line = format_assumed(p)
    assert line.startswith("assumed, not given by the source") and "imu.accel.vrw_ugpshz = 2 ug/sqrt(Hz)" in line
    plain = load_problem(PROBLEMS / "mems.toml")
    assert assumed_values(plain) == [] and format_assumed(plain) == ""


@pytest.mark.parametrize("value,why", [
    ('["imu.gyro.nonsense"]', "not a problem key"),
    ('["problem.name"]', "not a problem key that holds a number"),
    ('["site.latitude_deg", "site.latitude_deg"]', "keys repeat"),
    ('"imu.gyro.arw_dpsh"', "wrong type"),
])
def test_assumed_keys_are_checked(value, why):
    import re
    base = (PROBLEMS / "paper_two_position.toml").read_text()
    text = re.sub(r"^assumed = \[.*?\]\n", f"assumed = {value}\n", base, count=1, flags=re.S | re.M)
    assert text != base
    with pytest.raises(ProblemError, match="problem.assumed") as err:
        loads_problem(text, "a.toml")
    assert why in str(err.value)

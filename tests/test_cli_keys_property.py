"""Property-based: every numeric problem key, inside and far outside its range, through the CLI.

``check``, ``design --starts 1`` and ``simulate --runs 2`` must end with exit status 0
or 2 (a design also 1: infeasible or failed, as its status and message say), never a
traceback, and print strict JSON (no NaN or infinity) with ``--json``.
Inside a range, the keys that set the size of the work (alignment time, sample and
update rates, positions, iterations, samples, oscillation periods) are drawn from a
cheaper part of it, so the test stays fast; the refusal of large work is the budget
module's (tests/test_cli.py). Everything else is drawn from its whole physical range.
"""

import contextlib
import io
import json
import math
import tomllib

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from conftest import FULL, PROBLEMS
from schedopt.cli import main
from schedopt.keys import KEYS

BASE = tomllib.loads((PROBLEMS / "paper_two_position.toml").read_text())
NUMERIC = [k for k in KEYS if k.kind in ("num", "vec3", "vec6", "int")]
#: Upper ends inside the range that keep one design or two simulated runs short.
CHEAP_HI = {"alignment.fine_s": 600.0, "alignment.coarse_s": 300.0, "imu.sample_rate_hz": 400.0,
            "filter.measurement_rate_hz": 10.0, "family.positions": 4, "family.min_dwell_s": 100.0,
            "solver.max_iter": 2000, "uncertainty.samples": 16, "solver.starts": 4}
#: Lower ends inside the range, likewise (a 0.02 s sway needs a fine quadrature).
CHEAP_LO = {"truth.sway.period_s": 1.0, "truth.vibration.period_s": 1.0, "solver.grid_step_deg": 10.0,
            "solver.tol": 1e-10, "mechanism.max_rate_dps": 1.0, "mechanism.max_accel_dps2": 1.0}


def _toml_value(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(v)


def _toml(data):
    """A TOML text of nested tables of scalars and lists."""
    lines = []

    def table(name, body):
        scalars = {k: v for k, v in body.items() if not isinstance(v, dict)}
        if scalars or not body:
            lines.append(f"[{name}]")
            lines.extend(f"{k} = {_toml_value(v)}" for k, v in scalars.items())
        for k, v in body.items():
            if isinstance(v, dict):
                table(f"{name}.{k}", v)

    for name, body in data.items():
        table(name, body)
    return "\n".join(lines) + "\n"


def _with(key, value):
    data = json.loads(json.dumps(BASE))
    node = data
    for part in key.table.split("."):
        node = node.setdefault(part, {})
    node[key.name] = value
    return data


@st.composite
def _value(draw, k):
    lo = k.lo if k.lo is not None else -1e6
    hi = k.hi if k.hi is not None else 1e6
    lo_c = max(lo, CHEAP_LO.get(k.path, lo))
    hi_c = min(hi, CHEAP_HI.get(k.path, hi))
    if k.kind == "int":
        inside = draw(st.integers(int(math.ceil(lo_c)), int(max(math.ceil(lo_c), math.floor(hi_c)))))
    else:
        inside = draw(st.floats(lo_c, hi_c, allow_nan=False))
    outside = draw(st.sampled_from([lo - 1.0 - abs(lo) * 1e6, hi + 1.0 + abs(hi) * 1e6, -1e300, 1e300,
                                    float("nan"), float("inf"), "abc"]))
    value = draw(st.sampled_from([inside, outside]))
    if k.kind in ("vec3", "vec6") and isinstance(value, float) and draw(st.booleans()):
        n = 3 if k.kind == "vec3" else 6
        value = [value] + [float(np.clip(0.0, lo_c, hi_c))] * (n - 1)
    if k.kind == "int" and isinstance(value, float) and math.isfinite(value) and abs(value) < 1e18:
        value = int(value)
    return value


def _strict(text):
    def refuse(c):
        raise AssertionError(f"non-strict JSON constant {c}")
    return json.loads(text, parse_constant=refuse)


def _cli(argv):
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main(argv)
        except SystemExit as e:           # argparse
            code = e.code
    return code, out.getvalue(), err.getvalue()


def _check_run(argv):
    code, out, err = _cli(argv)
    assert code in (0, 1, 2), (argv, code, err[-2000:])
    assert "Traceback" not in err, err[-2000:]
    data = _strict(out)
    assert isinstance(data, dict)
    if code == 2:
        assert "error" in data and data["error"]["message"], data
    if code == 1:
        # Only a design may end so: infeasible or failed, said in its status and message.
        assert argv[0] == "design" and data["status"] in ("infeasible", "failed") and data["message"], data
    return code, data


@pytest.mark.parametrize("k", NUMERIC, ids=lambda k: k.path)
@settings(max_examples=40 if FULL else 8, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_check_any_numeric_key(tmp_path, k, data):
    value = data.draw(_value(k))
    path = tmp_path / "p.toml"
    path.write_text(_toml(_with(k, value)))
    code, _ = _check_run(["check", str(path), "--json"])
    inside = isinstance(value, (int, float)) and math.isfinite(value) \
        and (k.lo is None or value >= k.lo) and (k.hi is None or value <= k.hi)
    if not inside and not isinstance(value, list):
        assert code == 2, (k.path, value)


@pytest.mark.parametrize("k", NUMERIC, ids=lambda k: k.path)
@settings(max_examples=8 if FULL else 2, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_design_and_simulate_any_numeric_key(tmp_path, k, data):
    value = data.draw(_value(k))
    path = tmp_path / "p.toml"
    path.write_text(_toml(_with(k, value)))
    code, _ = _check_run(["check", str(path), "--json"])
    if code == 2:
        return                        # refused up front; design and simulate refuse alike
    _check_run(["design", str(path), "--starts", "1", "--json", "--no-progress"])
    _check_run(["simulate", str(path), "--runs", "2", "--json", "--no-progress"])


def test_non_finite_numbers_become_null_with_a_reason(capsys):
    from schedopt.cli._common import print_json
    print_json({"a": 1.0, "b": [float("nan"), 2.0], "c": {"d": np.inf}})
    out, err = capsys.readouterr()
    data = _strict(out)
    assert data["b"] == [None, 2.0] and data["c"]["d"] is None
    assert data["non_finite"]["paths"] == ["b[0]", "c.d"] and "null" in data["non_finite"]["reason"]
    assert "non-finite" in err

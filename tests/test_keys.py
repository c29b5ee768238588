"""The key table drives the parser, describe(), study units and the README reference."""

import re
from pathlib import Path

import numpy as np
import pytest

from schedopt import keys, units
from schedopt.problem import SCHEMA, ProblemError, describe, loads_problem
from schedopt.study.spec import key_unit

from conftest import PROBLEMS

ROOT = Path(__file__).resolve().parents[1]

BASE = """
[site]
latitude_deg = 34.2
[imu.gyro]
bias_dph = 0.005
[imu.accel]
bias_ug = 30
"""


WORLD = """
[truth]
measurement = "white"
measurement_noise_mps = 0.001
[truth.imu.gyro]
bias_value_dph = [0.003, -0.004, 0.002]
[truth.imu.accel]
bias_value_ug = [10, -20, 5]
[truth.sway]
amplitude_deg = [0.01, 0.02, 0.005]
[truth.vibration]
amplitude_mm = [0.1, 0.1, 0.2]
period_s = 0.5
[uncertainty]
sampling = "vertices"
[uncertainty.ranges]
"imu.gyro.arw_dpsh" = {min = 0.0005, max = 0.002}
"""


def test_world_and_uncertainty_sections():
    p = loads_problem(BASE + WORLD)
    assert p.world_differs and p.truth.base_motion and p.truth.measurement == "white"
    np.testing.assert_allclose(p.truth.gyro_bias_value, np.array([0.003, -0.004, 0.002]) * units.DPH, rtol=1e-15)
    np.testing.assert_allclose(p.truth.vibration.amplitude, [1e-4, 1e-4, 2e-4], rtol=1e-15)
    assert p.truth.gyro == p.imu.gyro          # keys not given take the filter's values
    assert p.uncertainty.ranges == (("imu.gyro.arw_dpsh", 0.0005, 0.002),)
    q = loads_problem(BASE)
    assert q.truth is None and not q.world_differs and q.world.measurement == "filter"
    for text, key in [('[truth]\nmeasurement = "white"\n', "truth.measurement_noise_mps"),
                      ("[truth.sway]\nperiod_s = 3\n", "truth.sway.amplitude_deg"),
                      ("[truth.imu.gyro]\nbias_value_dph = 1e5\n", "truth.imu.gyro.bias_value_dph"),
                      ("[truth.imu]\nbias_dph = 1\n", "truth.imu.bias_dph"),
                      ('[uncertainty.ranges]\n"site.height_m" = [1, 2]\n', "uncertainty.ranges.site.height_m"),
                      ('[uncertainty.ranges]\n"imu.gyro.arw_dpsh" = {min = 2, max = 1}\n',
                       "uncertainty.ranges.imu.gyro.arw_dpsh"),
                      ('[uncertainty.ranges]\n"imu.gyro.arw_dpsh" = [1e3]\n', "uncertainty.ranges.imu.gyro.arw_dpsh"),
                      ('[uncertainty]\nsampling = "scenarios"\n', "uncertainty.scenarios")]:
        with pytest.raises(ProblemError) as e:
            loads_problem(BASE + text, "w.toml")
        assert f"w.toml: {key}" in str(e.value), str(e.value)


def test_readme_reference_is_the_key_table():
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    m = re.search(r"<!-- keys -->\n(.*?)\n<!-- /keys -->", text, re.S)
    assert m, "README has no generated key reference"
    assert m.group(1) == keys.reference_markdown(), "regenerate: python -c \"from schedopt.keys import write_readme_reference; write_readme_reference('README.md')\""


def test_every_key_is_parsed_and_described():
    assert {k.path for k in keys.KEYS} == {f"{t}.{n}" for t, names in SCHEMA.items() for n in names}
    p = loads_problem((PROBLEMS / "paper_two_position.toml").read_text() + WORLD)
    described = {f"{sec}.{name}" for sec, rows in describe(p).items() for name, _, _ in rows}
    for k in keys.KEYS:
        if k.field is not None:
            assert k.path in described, k.path
    # Without a [truth] or [uncertainty] the world is the filter's model and nothing is uncertain.
    plain = describe(loads_problem((PROBLEMS / "paper_two_position.toml").read_text()))
    assert not any(sec.startswith(("truth", "uncertainty")) for sec in plain)
    assert key_unit("imu.gyro.arw_dpsh") == "deg/sqrt(h)" and key_unit("family.positions") == ""


def _numeric_keys():
    return [k for k in keys.KEYS if k.kind in ("num", "vec3", "vec6") and k.table not in ("reference", "problem")]


def _set(text, k, value):
    """Parsed ``text`` with one key set (its table created if needed)."""
    import tomllib
    data = tomllib.loads(text)
    node = data
    for part in k.table.split("."):
        node = node.setdefault(part, {})
    node[k.name] = value
    return data


@pytest.mark.parametrize("k", _numeric_keys(), ids=lambda k: k.path)
def test_values_outside_the_physical_range_are_refused(k):
    from schedopt.problem import parse_problem
    for bad in ([k.hi * 10 + 1] if k.hi is not None else []) + ([k.lo - 10 * (abs(k.lo) + 1)] if k.lo is not None else []):
        with pytest.raises(ProblemError) as e:
            parse_problem(_set(BASE, k, float(bad)), "range.toml")
        msg = str(e.value)
        assert msg.startswith(f"range.toml: {k.path}: ") and "physical range" in msg and "allowed" in msg, msg


def test_range_text_and_message_agree():
    h = keys.key("site.height_m")
    assert h.allowed == "a number with -10000 < value < 100000 [m]"
    assert h.out_of_range(1e6) and h.out_of_range(-1e4) and h.out_of_range(99999.0) is None
    v = keys.key("filter.velocity_noise_mps")
    assert v.out_of_range(1e-300) and v.out_of_range(1e-6) is None
    assert keys.key("reference.dwells_s").range_text() == "> 0 and <= 86400"


def test_byte_order_mark_is_accepted(tmp_path):
    from schedopt.problem import load_problem
    f = tmp_path / "bom.toml"
    f.write_bytes(b"\xef\xbb\xbf" + BASE.encode())
    p = load_problem(f)
    assert np.isclose(p.site.latitude, 34.2 * units.DEG, rtol=1e-15, atol=0)

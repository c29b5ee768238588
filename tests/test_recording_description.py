"""Data descriptions: presets, [data] mappings, validation errors naming the key and what is allowed."""

import numpy as np
import pytest
from numpy.testing import assert_allclose

from schedopt import units
from schedopt.problem import ProblemError
from schedopt.recording import KEYS, Description, default_description, description_from_dict, psins_preset
from schedopt.recording.description import axes_matrix, schedopt_layout


def test_psins_preset():
    d = description_from_dict({"preset": "psins"}, "p.toml")
    assert d == psins_preset()
    assert (d.format, d.kind, d.dataset, d.gyro_columns, d.accel_columns, d.time_column) == \
        ("psins-mat", "increments", "imu", (0, 1, 2), (3, 4, 5), 6)
    assert (d.gyro_unit, d.accel_unit, d.axes, d.euler, d.time_stamp) == ("rad", "m/s", "rfu", "psins", "end")
    assert default_description("run.MAT") == d
    assert default_description("run.h5") == schedopt_layout("hdf5")
    # Keys beside the preset override it.
    assert description_from_dict({"preset": "psins", "dataset": "imu1"}, "p").dataset == "imu1"


def test_units_convert_to_si():
    d = description_from_dict({"format": "csv", "kind": "rates", "gyro_unit": "deg/h", "accel_unit": "ug",
                               "time_unit": "ms"}, "p")
    assert_allclose([d.gyro_factor, d.accel_factor, d.time_factor], [units.DPH, units.UG, 1e-3], rtol=1e-15, atol=0)
    d = description_from_dict({"format": "csv", "gyro_unit": "arcsec", "accel_unit": "mm/s"}, "p")
    assert_allclose([d.gyro_factor, d.accel_factor], [units.ARCSEC, 1e-3], rtol=1e-15, atol=0)
    assert_allclose(description_from_dict({"format": "csv", "kind": "rates", "accel_unit": "g"}, "p").accel_factor,
                    9.80665, rtol=0, atol=0)


@pytest.mark.parametrize("axes, vectors", [
    ("rfu", np.eye(3)),
    ("frd", np.array([[0, 1, 0], [1, 0, 0], [0, 0, -1]])),
    ("flu", np.array([[0, 1, 0], [-1, 0, 0], [0, 0, 1]])),
    ("lbu", np.array([[-1, 0, 0], [0, -1, 0], [0, 0, 1]])),
])
def test_axes_matrices(axes, vectors):
    a = axes_matrix(axes)
    # Column i is where file axis i points in schedopt's frame; a proper rotation.
    assert_allclose(a, vectors.T, rtol=0, atol=0)
    assert_allclose(a @ a.T, np.eye(3), rtol=0, atol=0)
    assert_allclose(np.linalg.det(a), 1.0, rtol=0, atol=1e-15)


@pytest.mark.parametrize("mapping, key, text", [
    ({"format": "csv", "bogus": 1}, "data.bogus", "unknown key"),
    ({}, "data.format", "required key is missing"),
    ({"format": "xls"}, "data.format", "unknown format 'xls'"),
    ({"preset": "matlab"}, "data.preset", "unknown preset"),
    ({"preset": "psins", "format": "csv"}, "data.format", "the psins preset is a MAT file"),
    ({"format": "csv", "gyro_unit": "deg/s"}, "data.gyro_unit", "'deg/s' is a unit of rates"),
    ({"format": "csv", "kind": "rates", "accel_unit": "m/s"}, "data.accel_unit", "is a unit of increments"),
    ({"format": "csv", "kind": "speeds"}, "data.kind", "unknown kind"),
    ({"format": "csv", "axes": "rfd"}, "data.axes", "left-handed"),
    ({"format": "csv", "axes": "rru"}, "data.axes", "two letters name one axis"),
    ({"format": "csv", "axes": "xyz"}, "data.axes", "bad axes"),
    ({"format": "csv", "gyro_columns": ["a", "b"]}, "data.gyro_columns", "expected 3 columns"),
    ({"format": "csv", "gyro_columns": ["a", "b", "c"], "accel_columns": ["a", "d", "e"]}, "data.gyro_columns",
     "columns repeat"),
    ({"format": "csv", "time_column": "none"}, "data.sample_interval_s", "required when there is no time column"),
    ({"format": "csv", "sample_interval_s": -0.01}, "data.sample_interval_s", "bad value"),
    ({"format": "csv", "sample_interval_s": "0.01"}, "data.sample_interval_s", "expected a number"),
    ({"format": "csv", "header": "yes"}, "data.header", "expected true or false"),
    ({"format": "csv", "header": False}, "data.header", "column names need a header line"),
    ({"format": "csv", "dataset": "imu"}, "data.dataset", "a CSV file has no datasets"),
    ({"format": "npz", "gyro_columns": [0, 1, 2]}, "data.dataset", "need the 2-D table"),
    ({"format": "npz", "dataset": "imu"}, "data.gyro_columns", "without a dataset"),
    ({"format": "npz", "dataset": "imu", "gyro_columns": ["a", "b", "c"], "accel_columns": [3, 4, 5],
      "time_column": 6}, "data.dataset", "addressed by index"),
    ({"format": "csv", "gyro_columns": "w"}, "data.gyro_columns", "only for npz and hdf5"),
    ({"format": "csv", "time_unit": "min"}, "data.time_unit", "unknown unit"),
    ({"format": "csv", "time_stamp": "begin"}, "data.time_stamp", "unknown value"),
    ({"format": "csv", "euler": "nasa"}, "data.euler", "unknown convention"),
    ({"format": "csv", "integration": "trapezoid"}, "data.integration", "increments need none"),
    ({"format": "csv", "kind": "rates", "integration": "trapezoid", "time_stamp": "mid"}, "data.time_stamp",
     "instants"),
    ({"format": "csv", "gimbal_axis": "w"}, "data.gimbal_axis", "unknown axis"),
    ({"format": "csv", "delimiter": ";;"}, "data.delimiter", "bad delimiter"),
    ({"format": "csv", "time_tolerance": 0.9}, "data.time_tolerance", "bad value"),
    ({"format": "csv", "gyro_columns": [0, -1, 2]}, "data.gyro_columns", "expected 3 columns"),
    ({"preset": "psins", "dataset": "none", "gyro_columns": ["a", "b", "c"], "accel_columns": ["d", "e", "f"],
      "time_column": "t"}, "data.dataset", "columns of one matrix"),
    ({"preset": "psins", "dataset": "none"}, "data.gyro_columns", "give the columns' array names"),
    ("not a table", "data", "must be a table"),
])
def test_bad_mappings_name_the_key(mapping, key, text):
    with pytest.raises(ProblemError) as e:
        description_from_dict(mapping, "plan.toml")
    assert e.value.source == "plan.toml"
    assert e.value.key == key
    assert text in e.value.message
    assert str(e.value).startswith(f"plan.toml: {key}: ")


def test_allowed_values_listed():
    with pytest.raises(ProblemError, match=r"\(allowed: rad/s, mrad/s, deg/s, deg/h\)"):
        description_from_dict({"format": "csv", "kind": "rates", "gyro_unit": "rpm"}, "x")
    with pytest.raises(ProblemError, match="allowed: preset, format, kind"):
        description_from_dict({"format": "csv", "formt": "csv"}, "x")


def test_to_dict_round_trip_and_keys():
    for d in (psins_preset(), schedopt_layout("csv", "rates"), schedopt_layout("npz"),
              description_from_dict({"format": "hdf5", "time_column": "none", "sample_interval_s": 0.001,
                                     "gimbal_column": "table", "axes": "frd"}, "x")):
        m = d.to_dict()
        assert set(m) <= set(KEYS)
        assert description_from_dict(m, "x") == d


def test_direct_construction_validates():
    with pytest.raises(ProblemError, match="data description: data.format"):
        Description(format="txt")
    d = Description(format="csv", gyro_columns=["a", "b", "c"], accel_columns=["d", "e", "f"], time_column="t")
    assert d.gyro_columns == ("a", "b", "c")
    with pytest.raises(ProblemError, match="data.kind"):
        d.replace(kind="rate")


def test_writer_layouts_refuse_an_unknown_format_or_kind():
    assert schedopt_layout("npz", "rates").gyro_unit == "rad/s"
    with pytest.raises(ProblemError, match="kind"):
        schedopt_layout("csv", "angles")
    with pytest.raises(ProblemError, match="format"):
        schedopt_layout("xls")

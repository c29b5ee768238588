"""Shared problem factories (one place for the test problems)."""

import os
import pkgutil
from pathlib import Path

import matplotlib
import pytest

matplotlib.use("Agg")

from schedopt.problem import load_problem, loads_problem  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
PROBLEMS = ROOT / "problems"
#: Full-size slow tests when SCHEDOPT_FULL=1; reduced versions otherwise.
FULL = os.environ.get("SCHEDOPT_FULL", "") == "1"

_BASE = """
[problem]
name = "test"
[site]
latitude_deg = {lat}
height_m = 0.0
[imu]
sample_rate_hz = 100.0
[imu.gyro]
bias_dph = {gyro_bias}
arw_dpsh = {arw}
scale_factor_ppm = {gyro_sf}
[imu.accel]
bias_ug = {accel_bias}
vrw_ugpshz = {vrw}
scale_factor_ppm = {accel_sf}
[attitude]
pitch_deg = {pitch}
roll_deg = {roll}
heading_deg = {heading}
[alignment]
coarse_s = 60.0
fine_s = {fine}
[filter]
measurement_rate_hz = 1.0
velocity_noise_mps = {vel_noise}
initial_level_sigma_arcsec = 60.0
initial_heading_sigma_deg = 1.0
states = "{states}"
[mechanism]
axes = {axes}
max_rate_dps = {rate}
max_accel_dps2 = {accel}
ideal = {ideal}
[family]
positions = {positions}
min_dwell_s = 10.0
angle_min_deg = -360.0
angle_max_deg = 360.0
first_angle_deg = 0.0
axes = {axes}
"""


def public_modules():
    """Names of schedopt's public modules: no part starting with "_", the CLI left out."""
    import schedopt
    return sorted(m.name for m in pkgutil.walk_packages(schedopt.__path__, "schedopt.")
                  if not any(p.startswith("_") for p in m.name.split(".")[1:]) and m.name.split(".")[1] != "cli")


def make_problem(**kw):
    """A problem built from keyword overrides of a level, paper-like laser INS.

    Keys: lat, gyro_bias [deg/h], arw [deg/sqrt(h)], gyro_sf [ppm], accel_bias [ug],
    vrw [ug/sqrt(Hz)], accel_sf [ppm], pitch, roll, heading [deg], fine [s],
    vel_noise [m/s], states, axes (TOML list text), rate [deg/s], accel [deg/s^2],
    ideal (bool), positions.
    """
    d = dict(lat=34.2, gyro_bias=0.005, arw=0.0005, gyro_sf=0.0, accel_bias=30.0, vrw=10.0,
             accel_sf=0.0, pitch=0.0, roll=0.0, heading=0.0, fine=240.0, vel_noise=0.001,
             states="basic", axes='["z"]', rate=30.0, accel=30.0, ideal=False, positions=2)
    unknown = set(kw) - set(d)
    if unknown:
        raise TypeError(f"unknown problem overrides {sorted(unknown)}")
    d.update(kw)
    d["ideal"] = "true" if d["ideal"] else "false"
    return loads_problem(_BASE.format(**d), "test.toml")


@pytest.fixture
def paper_problem():
    return load_problem(PROBLEMS / "paper_two_position.toml")


@pytest.fixture
def single_problem():
    return load_problem(PROBLEMS / "paper_single_position.toml")

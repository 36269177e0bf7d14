"""gyro_sim.rigdata: the instrument file, CSV logs, other drivers' bags, and unwrapping onto the model's branch.

Quick tier: no DDS, no subprocess.  The foreign bags are written here with
rosbags' own writer (both storage plugins), with another driver's topic and
joint names, irregular stamps and a zero stamp.
"""

from __future__ import annotations

import math
from fractions import Fraction
from pathlib import Path
from typing import List, Optional, Sequence, Tuple

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from gyro_sim.errors import BagError, ParamsError, RigDataError
from gyro_sim.model.esg import alpha_from_k, base_matrix, k_from_alpha
from gyro_sim.model.stepper import EsgStepper
from gyro_sim.params import SIM_PARAMS, load_params_file, resolve
from gyro_sim.rigdata import (
    Columns,
    RigSeries,
    Unwrapping,
    free_rotation_change,
    instrument_from_values,
    load_instrument,
    onto_branch,
    parse_columns,
    read_csv_log,
    read_foreign_bag,
)
from gyro_sim.rigdata.foreign_bag import choose_topic

REPO = Path(__file__).resolve().parent.parent
U = 7.292115e-5
DAY_S = 2 * math.pi / U
EPOCH_S = 1_767_225_600.0  # 2026-01-01T00:00:00Z


def _params(tmp_path: Path, body: str, name: str = "instrument.yaml") -> Path:
    path = tmp_path / name
    path.write_text("gyro_sim:\n  ros__parameters:\n" + "".join(f"    {line}\n" for line in body.splitlines()))
    return path


def _csv(tmp_path: Path, text: str, name: str = "log.csv") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def _wrap_deg(a_rad: np.ndarray, zero_to_360: bool = False) -> np.ndarray:
    deg = np.degrees(a_rad)
    return np.mod(deg, 360.0) if zero_to_360 else np.mod(deg + 180.0, 360.0) - 180.0


def _same_axis(a1, a2, b1, b2, tol=1e-9):
    for x1, x2, y1, y2 in zip(a1, a2, b1, b2):
        assert np.allclose(k_from_alpha(x1, x2), k_from_alpha(y1, y2), atol=tol), (x1, x2, y1, y2)


def _model_run(base: str, hours: float, dt_s: float, torques: Optional[dict] = None, rho0_deg: float = 60.0):
    """(t_s, alpha1, alpha2) of the simulator's model, sampled every dt_s."""
    values = resolve({"base": base, "rho0_deg": rho0_deg, "sigma0_deg": 30.0, "m21": 0.0, "m22": 0.0,
                      **(torques or {})})
    stepper = EsgStepper(values)
    t, a1, a2 = [], [], []
    for i in range(int(hours * 3600 / dt_s) + 1):
        if i:
            stepper.advance(dt_s)
        t.append(i * dt_s)
        p = stepper.positions()
        a1.append(p[0])
        a2.append(p[1])
    return np.array(t), np.array(a1), np.array(a2)


# -- the instrument file -----------------------------------------------------------------------


def test_named_torques_are_nominal_and_the_others_unknown(tmp_path):
    path = _params(tmp_path, "model: esg\nlatitude_deg: 40.0\nbase: equatorial\nearth_rate: 7.3e-5\n"
                             "m21: 0.05\nm22: -0.02\nrho0_deg: 30.0")
    inst = load_instrument(path)
    assert inst.torques_nominal == {"m21": 0.05, "m22": -0.02}
    assert inst.torques_unknown == ("m11", "m12", "mc1", "mc2")
    assert (inst.model, inst.latitude_deg, inst.base, inst.earth_rate) == ("esg", 40.0, "equatorial", 7.3e-5)
    # the simulator would take m21 = 0.1 by default; the instrument starts every unknown torque at 0
    assert all(inst.values[n] == 0.0 for n in inst.torques_unknown)
    assert inst.values["unknown_torques"] == ["m11", "m12", "mc1", "mc2"]
    assert inst.values["rho0_deg"] == 60.0  # what a simulator would start from is not the rig's to say
    assert inst.unwrapping().base == base_matrix("equatorial") and inst.unwrapping().earth_rate == 7.3e-5


def test_a_file_naming_no_torque_leaves_all_six_unknown_and_custom_base_is_kept(tmp_path):
    inst = load_instrument(_params(tmp_path, "base: custom\nbase_rpy_deg: [10.0, 20.0, 30.0]"))
    assert inst.torques_nominal == {} and len(inst.torques_unknown) == 6
    assert inst.base_rpy_deg == (10.0, 20.0, 30.0) and inst.latitude_deg == 55.8
    assert inst.unwrapping().base == base_matrix("custom", (10.0, 20.0, 30.0))


def test_unknown_torques_listed_are_unknown_even_with_a_value(tmp_path):
    """What an imported bag's /gyro/config carries: every torque valued, the unknown ones listed."""
    values = resolve({"m11": 0.01, "mc1": 0.02, "unknown_torques": ["m21", "mc1"]})
    inst = instrument_from_values(values, "/gyro/config")
    assert inst.torques_unknown == ("m21", "mc1")
    assert inst.torques_nominal == {"m11": 0.01, "m12": 0.0, "m22": 0.1, "mc2": 0.0}
    path = _params(tmp_path, "m21: 0.03\nunknown_torques: [m21]")
    assert load_instrument(path).torques_unknown == ("m11", "m12", "m21", "m22", "mc1", "mc2")


def test_a_gyrocompass_file_is_refused(tmp_path):
    path = _params(tmp_path, "model: gyrocompass\nperiod_north_s: 3600.0")
    with pytest.raises(ParamsError, match=r"instrument\.yaml: model 'gyrocompass': rig data is read for the "
                                          r"electrostatic gyroscope \(model: esg\) only"):
        load_instrument(path)


@pytest.mark.parametrize("value, words", [
    ("[m21, m99]", r"unknown_torques: 'm99' is not one of m11, m12, m21, m22, mc1, mc2"),
    ("[m21, m21]", r"unknown_torques names m21 more than once"),
    ("m21", r"unknown_torques must be a list of names, got 'm21'"),
    ("[1.0]", r"unknown_torques must be a list of names, got \[1\.0\]"),
])
def test_the_params_loader_checks_unknown_torques(tmp_path, value, words):
    path = _params(tmp_path, f"unknown_torques: {value}")
    with pytest.raises(ParamsError, match=rf"instrument\.yaml: {words}"):
        load_params_file(path)


def test_unknown_torques_is_a_string_array_in_the_table():
    spec = {s.name: s for s in SIM_PARAMS}["unknown_torques"]
    assert spec.kind == "string[]" and spec.default == [] and spec.read_only and spec.models == ("esg",)
    assert spec.check(["m11", "mc2"]) is None and spec.check(()) is None
    assert spec.coerce(("m11",)) == ["m11"]
    assert spec.range_text() == "m11 | m12 | m21 | m22 | mc1 | mc2"
    assert resolve({})["unknown_torques"] == []


def test_a_missing_instrument_file_is_one_line(tmp_path):
    with pytest.raises(ParamsError, match=r"nope\.yaml: no such parameter file"):
        load_instrument(tmp_path / "nope.yaml")


# -- unwrapping --------------------------------------------------------------------------------

ANGLES = st.floats(min_value=-4 * math.pi, max_value=4 * math.pi, allow_nan=False)


@settings(max_examples=200, deadline=None)
@given(a1=ANGLES, a2=ANGLES)
def test_the_branch_is_the_same_spin_axis_with_the_inner_ring_within_90_degrees(a1, a2):
    b1, b2 = onto_branch(np.array([0.0]), np.array([a1]), np.array([a2]))
    assert abs(b2[0]) <= math.pi / 2 + 1e-12
    assert -math.pi - 1e-12 <= b1[0] <= math.pi + 1e-12
    _same_axis([a1], [a2], b1, b2)


def test_a_pose_past_90_degrees_is_alpha1_plus_pi_and_pi_minus_alpha2():
    b1, b2 = onto_branch(np.array([0.0, 60.0]), np.radians([10.0, 11.0]), np.radians([100.0, 101.0]))
    assert np.allclose(np.degrees(b2), [80.0, 79.0]) and np.allclose(np.degrees(b1), [-170.0, -169.0])
    b1, b2 = onto_branch(np.array([0.0]), np.radians([10.0]), np.radians([-120.0]))
    assert np.allclose(np.degrees(b2), [-60.0]) and np.allclose(np.degrees(b1), [-170.0])
    # and the model's own inverse agrees: the branch alpha_from_k takes
    ref = alpha_from_k(k_from_alpha(math.radians(10.0), math.radians(100.0)), b1[0])
    assert np.allclose(ref, (math.radians(-170.0), math.radians(80.0)))


@pytest.mark.parametrize("zero_to_360", [False, True], ids=["pm180", "0-360"])
def test_wrapped_encoders_unwrap_to_the_model_motion(zero_to_360):
    """Three days of the model in the equatorial base (alpha1 turns once a sidereal day): wrapped
    as an encoder reports it, unwrapped back to the model's continuous alpha1."""
    t, a1, a2 = _model_run("equatorial", 72.0, 600.0, {"m21": 0.02, "m22": 0.01})
    assert a1.max() - a1.min() > 4 * math.pi  # several turns
    w1, w2 = np.radians(_wrap_deg(a1, zero_to_360)), np.radians(_wrap_deg(a2, zero_to_360))
    b1, b2 = onto_branch(t, w1, w2)
    assert np.allclose(b2, a2, atol=1e-12)
    assert np.allclose(b1 - a1, (b1 - a1)[0], atol=1e-12) and abs((b1 - a1)[0]) < 1e-12


def test_free_rotation_is_the_model_with_no_torque():
    for base, rho0 in (("polar", 60.0), ("equatorial", 40.0), ("polar", 20.0)):
        t, a1, a2 = _model_run(base, 14.0, 14 * 3600.0, rho0_deg=rho0)
        got = free_rotation_change(a1[0], a2[0], t[1], U, base_matrix(base))
        assert got == pytest.approx(a1[1] - a1[0], abs=1e-7), base


def test_a_gap_longer_than_a_half_turn_is_bridged_by_the_torque_free_motion():
    """A 14 h gap in the equatorial base: alpha1 moves about 210 degrees, which the nearest turn
    gets wrong; the torque-free prediction takes the right one."""
    t, a1, a2 = _model_run("equatorial", 48.0, 300.0, {"m21": 0.01})
    keep = (t < 10 * 3600) | (t > 24 * 3600)
    t, a1, a2 = t[keep], a1[keep], a2[keep]
    b1, _ = onto_branch(t, np.radians(_wrap_deg(a1)), np.radians(_wrap_deg(a2)))
    assert np.allclose(b1, a1, atol=1e-9)
    naive = np.unwrap(np.radians(_wrap_deg(a1)))
    assert not np.allclose(naive, a1, atol=1)  # the data alone would lose the turn


def test_a_6_hour_gap_takes_the_turn_the_predictor_chooses():
    """alpha1 at four turns a day: over a 6 h gap it moves a turn and 1 degree.  The torque-free
    motion (a quarter turn) would choose 1 degree; the predictor's motion chooses the whole turn."""
    rate = 4 * U
    t = np.concatenate((np.arange(0, 6 * 3600, 120.0), np.arange(12 * 3600, 20 * 3600, 120.0)))
    truth = 0.3 + rate * t
    a2 = np.full_like(t, 0.2)
    wrapped = np.radians(_wrap_deg(truth))
    how = Unwrapping(base=base_matrix("equatorial"), predictor=lambda ts: 0.3 + rate * ts)
    b1, b2 = onto_branch(t, wrapped, a2, how)
    assert np.allclose(b1, truth, atol=1e-9) and np.allclose(b2, a2)
    free, _ = onto_branch(t, wrapped, a2, Unwrapping(base=base_matrix("equatorial")))
    after = t > 6 * 3600
    assert np.allclose(free[after] - truth[after], -2 * math.pi, atol=1e-9)


@settings(max_examples=60, deadline=None)
@given(steps=st.lists(st.floats(min_value=-0.45, max_value=0.45), min_size=1, max_size=60),
       start=st.floats(min_value=-math.pi, max_value=math.pi), inner=st.floats(min_value=-1.5, max_value=1.5),
       zero_to_360=st.booleans())
@example(steps=[0.0], start=3.1415926535897927, inner=0.0, zero_to_360=False)  # the seam (found by hypothesis)
def test_any_motion_under_half_a_turn_a_step_unwraps_exactly(steps, start, inner, zero_to_360):
    """Steps of up to 0.45 turn between samples a minute apart (no gap): the nearest turn is the right one.
    Without a predictor the first sample's turn is the encoder's, in [-pi, pi]: a start at the seam itself
    (pi - 4e-16, which an encoder wrapped to +-180 deg reports as -180) is the same angle a turn away, and
    every step from there is exact."""
    truth = start + 2 * math.pi * np.concatenate(([0.0], np.cumsum(steps)))
    t = 60.0 * np.arange(len(truth))
    a2 = np.full_like(truth, inner)
    b1, b2 = onto_branch(t, np.radians(_wrap_deg(truth, zero_to_360)), np.radians(_wrap_deg(a2, zero_to_360)))
    assert np.allclose(np.diff(b1), np.diff(truth), atol=1e-9) and np.allclose(b2, a2, atol=1e-12)
    assert abs(math.remainder(b1[0] - truth[0], 2 * math.pi)) < 1e-9
    if abs(start) < math.pi - 1e-9:  # off the seam: the very turn
        assert np.allclose(b1, truth, atol=1e-9)


def test_the_predictor_chooses_the_first_samples_turn():
    how = Unwrapping(predictor=lambda ts: 4 * math.pi + 0.1)
    b1, _ = onto_branch(np.array([0.0, 60.0]), np.array([0.1, 0.2]), np.array([0.0, 0.0]), how)
    assert np.allclose(b1, [4 * math.pi + 0.1, 4 * math.pi + 0.2])


# -- CSV logs ----------------------------------------------------------------------------------


def _log_text(t: Sequence, a1: Sequence, a2: Sequence, header: str = "time,alpha1,alpha2", fmt: str = "{}") -> str:
    return header + "\n" + "".join(f"{fmt.format(float(x))},{float(y)!r},{float(z)!r}\n" for x, y, z in zip(t, a1, a2))


def test_a_csv_round_trip_in_radians(tmp_path):
    t, a1, a2 = _model_run("equatorial", 24.0, 120.0, {"m21": 0.02})
    path = _csv(tmp_path, _log_text(t, a1, a2))
    s = read_csv_log(path)
    assert np.array_equal(s.stamps_ns, np.round(t * 1e9).astype(np.int64))
    assert np.allclose(s.alpha1, a1, atol=1e-12) and np.allclose(s.alpha2, a2, atol=1e-12)
    assert s.samples_skipped == 0 and s.lines.tolist() == list(range(2, len(t) + 2))
    assert s.stamps_ns.dtype == np.int64 and s.source == f"{path} (time=time,alpha1=alpha1,alpha2=alpha2, rad)"
    assert np.allclose(s.t_s, t - t[0], atol=1e-9)
    with pytest.raises(ValueError, match="stamps, angles and lines differ in length"):
        RigSeries(s.stamps_ns, s.alpha1[:-1], s.alpha2, 0, "x")


def test_comments_other_columns_degrees_negated_columns_and_missing_cells(tmp_path):
    t, a1, a2 = _model_run("equatorial", 30.0, 300.0, {"m21": 0.02})
    rows = ["# rig 7, outer ring counts the other way", "# exported by logger 2.1",
            "stamp, temperature_c, outer_deg, inner_deg"]
    for i, (x, y, z) in enumerate(zip(t, a1, a2)):
        outer = "" if i == 5 else f"{-_wrap_deg(np.array([y]))[0]:.12f}"
        inner = "NaN" if i == 9 else f"{_wrap_deg(np.array([z]), True)[0]:.12f}"
        rows.append(f"{EPOCH_S + x:.3f}, 21.5, {outer}, {inner}")
        if i == 3:
            rows.append("# a comment in the middle")
    path = _csv(tmp_path, "\n".join(rows) + "\n")
    s = read_csv_log(path, "time=stamp,alpha1=-outer_deg,alpha2=inner_deg", units="deg")
    keep = np.ones(len(t), bool)
    keep[[5, 9]] = False
    assert s.samples_skipped == 2 and len(s) == len(t) - 2
    assert np.allclose(s.alpha1, a1[keep], atol=1e-9) and np.allclose(s.alpha2, a2[keep], atol=1e-9)
    assert s.stamps_ns[0] == round((EPOCH_S + t[0]) * 1e9)
    assert s.lines[:4].tolist() == [4, 5, 6, 7] and s.lines[4] == 9  # the comment line counted


def test_iso_times_with_and_without_an_offset(tmp_path):
    text = ("time,alpha1,alpha2\n"
            "2026-01-01T00:00:00,0.1,0.2\n"          # no offset: UTC
            "2026-01-01T01:02:00+01:00,0.2,0.2\n"    # 00:02 UTC
            "2026-01-01 00:04:00.5Z,0.3,0.2\n"
            "2026-01-01T00:36:00.25-0030,0.4,0.2\n")  # 01:06:00.25 UTC
    s = read_csv_log(_csv(tmp_path, text))
    base = int(EPOCH_S) * 10 ** 9
    assert (s.stamps_ns - base).tolist() == [0, 120 * 10 ** 9, 240_500_000_000, 3_960_250_000_000]


def test_epoch_seconds_and_any_origin(tmp_path):
    s = read_csv_log(_csv(tmp_path, "time,alpha1,alpha2\n1767225600.25,0,0\n1767225720.5,0.01,0\n"))
    assert s.stamps_ns.tolist() == [1_767_225_600_250_000_000, 1_767_225_720_500_000_000]
    s = read_csv_log(_csv(tmp_path, "time,alpha1,alpha2\n-60,0,0\n0,0.01,0\n1e2,0.02,0\n", "neg.csv"))
    assert s.stamps_ns.tolist() == [-60 * 10 ** 9, 0, 100 * 10 ** 9]


def test_the_columns_option():
    assert parse_columns("alpha1=-outer, time=t") == Columns("t", "outer", "alpha2", -1.0, 1.0)
    assert parse_columns("alpha2=-b").text() == "time=time,alpha1=alpha1,alpha2=-b"


@pytest.mark.parametrize("text, words", [
    ("time=t,alpha3=x", r"columns: 'alpha3=x' is not ROLE=COLUMN with ROLE one of time, alpha1, alpha2"),
    ("time", r"columns: 'time' is not ROLE=COLUMN"),
    ("alpha1=-", r"columns: 'alpha1=-' is not ROLE=COLUMN"),
    ("time=a,time=b", r"columns: time is given twice"),
    ("time=-t", r"columns: time cannot be negated"),
])
def test_a_bad_columns_option_is_refused(text, words):
    with pytest.raises(RigDataError, match=words):
        parse_columns(text)


GOOD_HEAD = "# log\ntime,alpha1,alpha2\n0,0.1,0.2\n"
BAD_CSVS = {
    "not a number": (GOOD_HEAD + "120,abc,0.2\n", r"line 4: column 'alpha1': 'abc' is not a number"),
    "infinite": (GOOD_HEAD + "120,0.1,inf\n", r"line 4: column 'alpha2': 'inf' is not a finite angle"),
    "time repeats": (GOOD_HEAD + "120,0.1,0.2\n120,0.1,0.2\n",
                     r"line 5: column 'time': time '120' does not come after '120' \(line 4\): times must increase"),
    "time goes back": (GOOD_HEAD + "# c\n-5,0.1,0.2\n", r"line 5: column 'time': time '-5' does not come after '0'"),
    "time not a number": (GOOD_HEAD + "12s,0.1,0.2\n",
                          r"line 4: column 'time': '12s' is not a time in seconds \(the first row's is\)"),
    "time empty": (GOOD_HEAD + ",0.1,0.2\n", r"line 4: column 'time': '' is empty: every row needs a time"),
    "time not ISO": ("time,alpha1,alpha2\n2026-01-01T00:00:00Z,0,0\nyesterday,0,0\n",
                     r"line 3: column 'time': 'yesterday' is not an ISO 8601 time"),
    "time huge": (GOOD_HEAD + "1e12,0.1,0.2\n", r"line 4: column 'time': '1e12' is not a usable time"),
    "missing column": ("time,outer,alpha2\n0,0,0\n", r"no column 'alpha1' \(alpha1\) in the header \(line 1\): "
                                                    r"its columns are time, outer, alpha2"),
    "twice": ("time,alpha1,alpha1,alpha2\n0,0,0,0\n", r"column 'alpha1' appears twice in the header \(line 1\)"),
    "short row": (GOOD_HEAD + "120,0.1\n", r"line 4: 2 fields where the header \(line 2\) has 3"),
    "empty": ("", r"empty file: a CSV log needs a header row and data rows"),
    "blank": ("\n  \n", r"empty file"),
    "only comments": ("# nothing\n# here\n", r"only comments"),
    "no rows": ("# c\ntime,alpha1,alpha2\n", r"no data rows after the header \(line 2\)"),
    "no header": ("0,0.1,0.2\n1,0.1,0.2\n", r"no column 'time' \(time\) in the header \(line 1\)"),
    "open quote": ('time,"alpha1,alpha2\n0,1,2\n', r"not a CSV pyarrow can read: CSV parse error"),
}


@pytest.mark.parametrize("kind", list(BAD_CSVS))
def test_a_bad_csv_is_one_line_naming_the_line_or_column(tmp_path, kind):
    text, words = BAD_CSVS[kind]
    path = _csv(tmp_path, text, f"{kind.replace(' ', '_')}.csv")
    with pytest.raises(RigDataError, match=rf"^{path}: {words}") as info:
        read_csv_log(path)
    assert "\n" not in str(info.value)


def test_binary_files_and_missing_files_are_refused(tmp_path):
    path = tmp_path / "x.csv"
    path.write_bytes(b"time,alpha1,alpha2\n0,0,0\n\x89PNG\x00\x01\n")
    with pytest.raises(RigDataError, match=r"x\.csv: line 3: not text \(binary content\)"):
        read_csv_log(path)
    path.write_bytes(b"time,alpha1\xff,alpha2\n")
    with pytest.raises(RigDataError, match=r"x\.csv: line 1: not text"):
        read_csv_log(path)
    with pytest.raises(RigDataError, match=r"gone\.csv: no such file"):
        read_csv_log(tmp_path / "gone.csv")
    with pytest.raises(RigDataError, match=r"cannot read it"):
        read_csv_log(tmp_path)
    with pytest.raises(RigDataError, match=r"units must be one of rad, deg, got 'grad'"):
        read_csv_log(_csv(tmp_path, GOOD_HEAD), units="grad")


@settings(max_examples=40, deadline=None)
@given(steps=st.lists(st.floats(min_value=1.0, max_value=300.0), min_size=2, max_size=40),
       start=st.floats(min_value=-1e9, max_value=2e9), deg=st.booleans(), crlf=st.booleans())
def test_any_increasing_times_read_back(tmp_path_factory, steps, start, deg, crlf):
    t = start + np.cumsum(steps)
    a1 = 0.3 + U * (t - t[0])
    scale = 180 / math.pi if deg else 1.0
    text = _log_text(t, a1 * scale, np.full_like(t, 0.1) * scale, fmt="{!r}")
    path = tmp_path_factory.mktemp("h") / "log.csv"
    path.write_bytes(text.replace("\n", "\r\n" if crlf else "\n").encode())
    s = read_csv_log(path, units="deg" if deg else "rad")
    exact = np.array([round(Fraction(repr(float(x))) * 10 ** 9) for x in t], dtype=np.int64)
    # ns from the decimal text itself, to float64's resolution (a quarter of a microsecond at epoch seconds)
    assert (np.abs(s.stamps_ns - exact) <= 1 + np.abs(t) * 1e9 * 2.0 ** -52).all()
    assert np.allclose(s.alpha1, a1, atol=1e-9)


# -- other drivers' bags -----------------------------------------------------------------------


def _write_bag(path: Path, storage: str, topics: dict) -> Path:
    """A rosbag2 bag from rosbags' own writer: {topic: [(receive_ns, stamp_ns, names, positions)]}."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_JAZZY)
    JointState, Header, Time = (ts.types[n] for n in ("sensor_msgs/msg/JointState", "std_msgs/msg/Header",
                                                       "builtin_interfaces/msg/Time"))
    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    with Writer(path, version=9, storage_plugin=plugin) as writer:
        for topic, msgs in topics.items():
            conn = writer.add_connection(topic, JointState.__msgtype__, typestore=ts)
            for received, stamp, names, positions in msgs:
                msg = JointState(header=Header(stamp=Time(sec=stamp // 10 ** 9, nanosec=stamp % 10 ** 9),
                                               frame_id="rig"),
                                 name=list(names), position=np.array(positions, dtype=np.float64),
                                 velocity=np.array([], dtype=np.float64), effort=np.array([], dtype=np.float64))
                writer.write(conn, received, ts.serialize_cdr(msg, JointState.__msgtype__))
    return path


def _driver_messages(n: int = 60) -> Tuple[List, np.ndarray, np.ndarray, np.ndarray]:
    """A driver's messages: joints (wheel, inner, outer) in its own order, irregular stamps
    (jitter, a drop, a 6 h gap), epoch time, one zero stamp, encoders wrapped to +-180 degrees."""
    rng = np.random.default_rng(3)
    t = EPOCH_S + np.cumsum(rng.uniform(60, 180, n))
    t[n // 2:] += 6 * 3600
    truth1 = -2.5 + U * (t - t[0])
    truth2 = 0.3 + 0.01 * np.sin(U * (t - t[0]))
    msgs = []
    for i, (x, y, z) in enumerate(zip(t, truth1, truth2)):
        stamp = int(round(x * 1e9))
        wrapped = math.remainder(y, 2 * math.pi)
        msgs.append((stamp + 5_000_000, 0 if i == 7 else stamp, ("wheel", "inner", "outer"), (9.9, z, wrapped)))
    msgs.append((msgs[-1][0] + 10 ** 9, msgs[-1][1] + 10 ** 9, ("wheel",), (1.0,)))  # no gimbal joints: skipped
    stamps = np.array([m[1] if m[1] else m[0] for m in msgs[:-1]], dtype=np.int64)
    return msgs, stamps, truth1, truth2


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_a_drivers_bag_reads_by_joint_name_with_receive_time_for_a_zero_stamp(tmp_path, storage):
    msgs, stamps, truth1, truth2 = _driver_messages()
    bag = _write_bag(tmp_path / f"rig_{storage}", storage, {"/rig/joint_states": msgs})
    s = read_foreign_bag(bag, joints=("outer", "inner"))
    assert np.array_equal(s.stamps_ns, stamps)
    assert s.stamps_ns[7] == msgs[7][0]  # the zero stamp: the bag's receive time
    assert np.allclose(s.alpha1, truth1, atol=1e-12) and np.allclose(s.alpha2, truth2, atol=1e-12)
    assert s.samples_skipped == 1 and s.lines is None
    assert s.source == f"{bag} topic /rig/joint_states joints outer, inner"


def test_mcap_and_sqlite3_give_the_same_series(tmp_path):
    msgs, *_ = _driver_messages()
    a = read_foreign_bag(_write_bag(tmp_path / "a", "mcap", {"/arm/js": msgs}), joints=("outer", "inner"))
    b = read_foreign_bag(_write_bag(tmp_path / "b", "sqlite3", {"/arm/js": msgs}), joints=("outer", "inner"))
    assert np.array_equal(a.stamps_ns, b.stamps_ns) and np.array_equal(a.alpha1, b.alpha1)


def test_stamps_out_of_order_are_sorted_and_a_repeated_one_kept_once(tmp_path):
    names = ("alpha2", "alpha1")
    msgs = [(1, 3 * 10 ** 9, names, (0.1, 0.3)), (2, 1 * 10 ** 9, names, (0.1, 0.1)),
            (3, 2 * 10 ** 9, names, (0.1, 0.2)), (4, 2 * 10 ** 9, names, (0.1, 0.25)),
            (5, 4 * 10 ** 9, names, (float("nan"), 0.4))]
    s = read_foreign_bag(_write_bag(tmp_path / "b", "mcap", {"/js": msgs}))
    assert s.stamps_ns.tolist() == [10 ** 9, 2 * 10 ** 9, 3 * 10 ** 9]
    assert np.allclose(s.alpha1, [0.1, 0.2, 0.3]) and s.samples_skipped == 2


def test_the_projects_own_layout_reads_its_gimbal_topic_never_the_truth(tmp_path):
    names = ("alpha1", "alpha2")
    gimbal = [(i, (i + 1) * 10 ** 9, names, (0.1 * i, 0.2)) for i in range(5)]
    truth = [(i, (i + 1) * 10 ** 9, names, (9.0, 0.0)) for i in range(5)]
    bag = _write_bag(tmp_path / "own", "mcap", {"/rig1/gyro/gimbal_truth": truth, "/rig1/gyro/gimbal": gimbal,
                                                "/other/joint_states": truth})
    s = read_foreign_bag(bag)
    assert np.allclose(s.alpha1, [0.1 * i for i in range(5)]) and "topic /rig1/gyro/gimbal " in s.source
    assert np.allclose(read_foreign_bag(bag, topic="/other/joint_states").alpha1, math.remainder(9.0, 2 * math.pi))


def test_the_simulators_own_bag_reads_as_its_decoder_does():
    """bags/equatorial_fig2_4 (the simulator's recording): rosbags through this reader against
    mcap_ros2's decoder of the same /gyro/gimbal messages."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    bag = REPO / "bags" / "equatorial_fig2_4"
    s = read_foreign_bag(bag)
    ref = []
    with open(next(bag.glob("*.mcap")), "rb") as f:
        for _schema, _channel, _message, msg in make_reader(f, decoder_factories=[DecoderFactory()]) \
                .iter_decoded_messages(topics=["/gyro/gimbal"]):
            stamp = msg.header.stamp.sec * 10 ** 9 + msg.header.stamp.nanosec
            ref.append((stamp, *msg.position))
    ref = np.array(sorted(ref))
    assert len(s) == len(ref) == 5274 and s.samples_skipped == 0
    assert np.array_equal(s.stamps_ns, ref[:, 0].astype(np.int64))
    assert np.allclose(s.alpha1, ref[:, 1], atol=1e-12) and np.allclose(s.alpha2, ref[:, 2], atol=1e-12)


def test_topic_choice_refusals():
    with pytest.raises(RigDataError, match=r"^B: 2 sensor_msgs/msg/JointState topics, give one as topic: /a, /b$"):
        choose_topic(["/b", "/a"], None, "B")
    with pytest.raises(RigDataError, match=r"^B: 2 .* topic: /n1/gyro/gimbal, /n2/gyro/gimbal$"):
        choose_topic(["/n1/gyro/gimbal", "/n2/gyro/gimbal"], None, "B")
    with pytest.raises(RigDataError, match=r"^B: no sensor_msgs/msg/JointState topic '/x' \(its JointState "
                                           r"topics: /a\)$"):
        choose_topic(["/a"], "/x", "B")
    with pytest.raises(RigDataError, match=r"^B: no sensor_msgs/msg/JointState topic in this bag$"):
        choose_topic([], None, "B")
    assert choose_topic(["/gyro/gimbal_truth", "/rig/js"], None, "B") == "/rig/js"


def test_bag_refusals(tmp_path):
    msgs, *_ = _driver_messages(5)
    bag = _write_bag(tmp_path / "rig", "sqlite3", {"/rig/joint_states": msgs, "/rig/other": msgs})
    with pytest.raises(RigDataError, match=r"rig: 2 sensor_msgs/msg/JointState topics, give one as topic: "
                                           r"/rig/joint_states, /rig/other"):
        read_foreign_bag(bag)
    with pytest.raises(RigDataError, match=r"rig: /rig/other has no joints alpha1, alpha2 \(its joints: inner, "
                                           r"outer, wheel\); give joints=A1,A2"):
        read_foreign_bag(bag, topic="/rig/other")
    with pytest.raises(RigDataError, match=r"joints must be two different names \(alpha1, alpha2\), got a, a"):
        read_foreign_bag(bag, joints=("a", "a"))
    with pytest.raises(BagError, match=r"nobag: no such bag"):
        read_foreign_bag(tmp_path / "nobag")
    (tmp_path / "empty_dir").mkdir()
    with pytest.raises(BagError, match=r"empty_dir: not a bag rosbags can read"):
        read_foreign_bag(tmp_path / "empty_dir")
    empty = _write_bag(tmp_path / "silent", "mcap", {"/js": []})
    with pytest.raises(RigDataError, match=r"silent: /js has no messages"):
        read_foreign_bag(empty)


def test_the_docs_examples_read_as_they_say(tmp_path):
    """docs/rig-data.md: its instrument file and its CSV log, as written there."""
    text = (REPO / "docs" / "rig-data.md").read_text()
    yaml_block = text.split("```yaml\n", 1)[1].split("```", 1)[0]
    csv_block = text.split("```text\n", 1)[1].split("```", 1)[0]
    (tmp_path / "rig.yaml").write_text(yaml_block)
    inst = load_instrument(tmp_path / "rig.yaml")
    assert inst.torques_nominal == {"m21": 0.05} and inst.torques_unknown == ("m11", "m12", "m22", "mc1", "mc2")
    s = read_csv_log(_csv(tmp_path, csv_block), "time=time,alpha1=-outer_deg,alpha2=inner_deg", units="deg")
    assert (s.stamps_ns - s.stamps_ns[0]).tolist() == [0, 120 * 10 ** 9] and s.lines.tolist() == [3, 4]
    assert np.allclose(np.degrees(s.alpha1), [-170.01, -181.07]) and np.allclose(np.degrees(s.alpha2), [10.0, 10.02])

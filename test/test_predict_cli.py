"""``gyro_predict`` run as a user runs it: a subprocess, table or --json.

Numbers are checked against test/reference.py (first-order rho*
to 0.001 deg; the full model's mean rho to 0.005 deg, multiplier to 0.005,
period to 1e-4) and the closed forms of section 8.  Every refusal is one
line on stderr, exit status 2, no traceback.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest
from reference import (
    EQUATORIAL_FIG2_4,
    FIG1_MU,
    FIG2_INNER_MU,
    FIG2_OUTER_MU,
    MOSCOW_BODY_TORQUE,
    MOSCOW_REALISTIC,
    MOSCOW_STABLE,
)

pytestmark = pytest.mark.ros  # every test runs gyro_predict as a subprocess

REPO = Path(__file__).resolve().parent.parent


def _run(*args: str, pre: str = "") -> subprocess.CompletedProcess:
    if pre:  # run main() in a prepared interpreter
        cmd = [sys.executable, "-c", f"{pre}\nfrom gyro_sim.app.predict import main\nmain({list(args)!r})"]
    else:
        cmd = [sys.executable, "-m", "gyro_sim.app.predict", *args]
    return subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=120)


def _json(*args: str) -> dict:
    out = _run(*args, "--json")
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout)


def _refused(out: subprocess.CompletedProcess, message: str) -> None:
    assert out.returncode == 2, (out.stdout, out.stderr)
    assert out.stdout == ""
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1, out.stderr
    assert lines[0].startswith("gyro_predict: error: ")
    assert message in lines[0]
    assert "Traceback" not in out.stderr


def test_default_is_moscow_stable_and_matches_the_reference():
    d = _json()
    assert d["model"] == "esg" and d["params"]["m21"] == 0.1 and d["params"]["base"] == "polar"
    (fo,) = d["first_order"]["cycles"]
    assert fo["mu"] == pytest.approx(FIG1_MU, abs=1e-3)
    assert fo["rho_deg"] == pytest.approx(MOSCOW_STABLE.first_order_rho_deg, abs=1e-3)
    assert fo["stable"] is True
    (ex,) = d["exact"]["cycles"]
    assert ex["mean_rho_deg"] == pytest.approx(MOSCOW_STABLE.mean_rho_deg, abs=0.005)
    assert ex["multiplier"] == pytest.approx(MOSCOW_STABLE.multiplier, abs=0.005)
    assert ex["period_tau"] == pytest.approx(MOSCOW_STABLE.period_tau, abs=1e-4)
    assert ex["stable"] is True
    assert set(ex) >= {"mean_rho_deg", "section_rho_deg", "period_tau", "multiplier", "stable"}
    assert ex["section_rho_deg"] == pytest.approx(math.degrees(math.acos(ex["section_mu"])), abs=1e-9)
    s = math.sin(math.radians(55.8))
    focus = d["polar_focus"]
    assert focus["lambda"] == pytest.approx(0.1 * s + 0.1 * (1 - 3 * s * s), abs=1e-12)
    assert focus["nu"] == pytest.approx(1.0, abs=1e-12)
    assert focus["alpha1c"] == pytest.approx(0.1 * math.cos(math.radians(55.8)) - 0.1 * math.sin(math.radians(111.6)),
                                             abs=1e-12)
    assert focus["alpha2c"] == 0.0


@pytest.mark.parametrize("ref", [MOSCOW_REALISTIC, MOSCOW_BODY_TORQUE], ids=lambda c: c.scenario)
def test_scenarios_match_the_reference(ref):
    d = _json("--scenario", ref.scenario)
    (ex,) = [c for c in d["exact"]["cycles"] if c["stable"]]
    assert ex["mean_rho_deg"] == pytest.approx(ref.mean_rho_deg, abs=0.005)
    assert ex["multiplier"] == pytest.approx(ref.multiplier, abs=0.005)
    assert ex["period_tau"] == pytest.approx(ref.period_tau, abs=1e-4)
    (fo,) = d["first_order"]["cycles"]
    assert fo["rho_deg"] == pytest.approx(ref.first_order_rho_deg, abs=1e-3)


def test_equatorial_scenario_params_file_and_no_polar_focus(tmp_path):
    f = tmp_path / "eq.yaml"
    f.write_text("gyro_sim:\n  ros__parameters:\n    base: equatorial\n    m21: 0.1\n    m22: -0.1\n    mc1: -0.1\n")
    d = _json("--params", str(f))
    assert [round(c["mu"], 3) for c in d["first_order"]["cycles"]] == [FIG2_INNER_MU, FIG2_OUTER_MU]
    assert [c["stable"] for c in d["first_order"]["cycles"]] == [False, True]
    stable = [c for c in d["exact"]["cycles"] if c["stable"]]
    assert len(d["exact"]["cycles"]) == 2 and len(stable) == 1
    assert stable[0]["mean_rho_deg"] == pytest.approx(EQUATORIAL_FIG2_4.mean_rho_deg, abs=0.005)
    assert stable[0]["multiplier"] == pytest.approx(EQUATORIAL_FIG2_4.multiplier, abs=0.005)
    assert stable[0]["period_tau"] == pytest.approx(EQUATORIAL_FIG2_4.period_tau, abs=1e-4)
    assert d["polar_focus"] is None
    assert d["params"]["base"] == "equatorial" and d["params"]["mc1"] == -0.1


def test_equatorial_fig2_curve_1_has_nothing():
    d = _json("--scenario", "equatorial_fig2_1")
    assert d["first_order"]["cycles"] == [] and d["exact"]["cycles"] == []


def test_table_for_people():
    out = _run("--scenario", "moscow_body_torque")
    assert out.returncode == 0, out.stderr
    text = out.stdout
    for piece in ("First order", "0.786059", "38.1813", "Full model", "33.1492", "6.29651", "0.8311",
                  "Gap", "-5.0321 deg", "Polar focus", "alpha2c", "stable"):
        assert piece in text, (piece, text)


def test_gyrocompass_is_delegated():
    d = _json("--scenario", "gyrocompass_normal")
    assert d["model"] == "gyrocompass" and d["params"]["model"] == "gyrocompass"
    assert {"equilibria", "period_north_s", "critical_period_s"} <= set(d)
    assert {e["kind"] for e in d["equilibria"]} <= {"stable", "unstable", "saddle", "centre"}
    table = _run("--scenario", "gyrocompass_normal")
    assert table.returncode == 0 and "gyrocompass" in table.stdout


def test_gyrocompass_theory_missing_is_one_line():
    # an interpreter in which the module cannot be imported
    out = _run("--scenario", "gyrocompass_normal",
               pre="import sys; sys.modules['gyro_sim.theory.compass_equilibria'] = None")
    _refused(out, "gyro_sim.theory.compass_equilibria is not installed")


def test_unknown_scenario():
    _refused(_run("--scenario", "nope"), "unknown scenario 'nope'; known: ")


def test_bad_yaml(tmp_path):
    f = tmp_path / "bad.yaml"
    f.write_text("gyro_sim: [\n")
    _refused(_run("--params", str(f)), "not valid YAML")


def test_bad_value(tmp_path):
    f = tmp_path / "bad.yaml"
    f.write_text("gyro_sim:\n  ros__parameters:\n    m21: fast\n")
    _refused(_run("--params", str(f)), "m21 must be a number, got str 'fast'")


def test_unknown_parameter_and_missing_file(tmp_path):
    f = tmp_path / "typo.yaml"
    f.write_text("gyro_sim:\n  ros__parameters:\n    m21x: 0.1\n")
    _refused(_run("--params", str(f)), "unknown parameter 'm21x'")
    _refused(_run("--params", str(tmp_path / "absent.yaml")), "no such parameter file")


def test_bad_options():
    _refused(_run("--bogus"), "unrecognized arguments: --bogus")
    _refused(_run("--scenario", "moscow_stable", "--params", "x.yaml"), "not allowed with argument")


def test_help():
    out = _run("--help")
    assert out.returncode == 0 and "--scenario" in out.stdout and "--json" in out.stdout

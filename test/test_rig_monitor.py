"""gyro_monitor on a rig's own data: a CSV, a foreign MCAP bag and a foreign sqlite3 bag of one simulated run.

The run is the project's own stepper seen through its sensor model (noise, bias,
quantisation), sampled at irregular stamps (jitter, drops, a 3 h gap); the
instrument file names no torque, so all six are unknown and started at 0.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from support import refusal_in_one_line
from test_rigdata import _write_bag

from gyro_sim.app.monitor import main
from gyro_sim.app.rig_analysis import analyse_series, torque_table
from gyro_sim.model.stepper import esg_params
from gyro_sim.params import resolve
from gyro_sim.rigdata import instrument_from_values, load_instrument, read_csv_log, read_foreign_bag
from gyro_sim.rigdata.simulated import simulate_log
from gyro_sim.theory import exact

TORQUES = {"m11": 0.005, "m12": 0.005, "m21": 0.1, "m22": 0.1, "mc1": 0.002, "mc2": -0.002}
SITE = {"model": "esg", "latitude_deg": 55.8, "base": "polar"}
EPOCH_S = 1_767_225_600.0
INSTRUMENT = "gyro_sim:\n  ros__parameters:\n" + "".join(f"    {k}: {v}\n" for k, v in SITE.items())


def _simulated_run(hours: float = 50.0, dt_s: float = 240.0, seed: int = 4):
    """(values, t_s, alpha1, alpha2): the simulator's measured angles at irregular stamps."""
    values = resolve({**SITE, **TORQUES, "rho0_deg": 55.0, "noise_sigma_rad": [2e-4, 2e-4],
                      "bias_rad": [1e-3, -5e-4], "quantization_rad": 1e-4, "noise_seed": seed})
    return (values, *simulate_log(values, hours, dt_s, jitter=0.2, drop=0.03, gap_start_h=20.0, gap_h=3.0,
                                  seed=seed))


@pytest.fixture(scope="module")
def rig(tmp_path_factory):
    """The run written as a CSV (degrees, wrapped, comment lines), a foreign MCAP and sqlite3 bag,
    and the instrument file."""
    d = tmp_path_factory.mktemp("rig")
    values, t_s, a1, a2 = _simulated_run()
    wrapped = np.array([math.remainder(x, 2 * math.pi) for x in a1])
    (d / "instrument.yaml").write_text(INSTRUMENT)
    lines = ["# rig 7, simulated", "# outer ring counts the other way", "time,temp_c,outer_deg,inner_deg"]
    lines += [f"{EPOCH_S + t:.6f},21.5,{-math.degrees(x):.8f},{math.degrees(y):.8f}"
              for t, x, y in zip(t_s, wrapped, a2)]
    (d / "log.csv").write_text("\n".join(lines) + "\n")
    msgs = [(int(round((EPOCH_S + t) * 1e9)) + 1000, int(round((EPOCH_S + t) * 1e9)), ("wheel", "inner", "outer"),
             (0.0, y, x)) for t, x, y in zip(t_s, wrapped, a2)]
    for storage in ("mcap", "sqlite3"):
        _write_bag(d / storage, storage, {"/rig/joint_states": msgs})
    return d, values


def _cycle_deg(values) -> float:
    return [c for c in exact.cycles(esg_params(values)) if c.stable][0].mean_rho_deg


def test_csv_mcap_and_sqlite3_of_one_run_give_the_same_answer(rig):
    d, values = rig
    inst = load_instrument(d / "instrument.yaml")
    assert inst.torques_unknown == tuple(TORQUES) and inst.torques_nominal == {}
    how = inst.unwrapping()
    series = [read_csv_log(d / "log.csv", "time=time,alpha1=-outer_deg,alpha2=inner_deg", "deg", how),
              read_foreign_bag(d / "mcap", "/rig/joint_states", ("outer", "inner"), how),
              read_foreign_bag(d / "sqlite3", None, ("outer", "inner"), how)]
    outs = [analyse_series(s, inst) for s in series]
    fits = [o["fitted_cycle"] for o in outs]
    assert all(f["status"] == "ok" for f in fits), [f["message"] for f in fits]
    truth = _cycle_deg(values)
    for f in fits:
        assert abs(f["mean_rho_deg"] - fits[0]["mean_rho_deg"]) < 1e-6
        assert abs(f["mean_rho_deg"] - truth) < 0.1
    # one seed: its 95% interval may miss (coverage over seeds is bench/bench_rig.py's); it is the error's size
    lo, hi = fits[0]["ci95_deg"]
    assert abs(fits[0]["mean_rho_deg"] - truth) < hi - lo, (fits[0]["mean_rho_deg"], lo, hi, truth)
    for o in outs:
        assert o["torques_unknown"] == list(TORQUES) and o["torques_nominal"] == {}
        assert o["sampling"]["gaps"] == 1 and 3 * 3600 - 300 < o["sampling"]["longest_gap_s"] < 3 * 3600 + 300
        assert "gap(s) longer than 5 median sample intervals" in o["message"] and o["warnings"]
        for name, row in o["torques"].items():
            assert row["source"] == "unknown" and row["start"] == 0.0
            assert row["identifiable"] is True and row["sd"] > 0.0
            assert abs(row["value"] - TORQUES[name]) < 5 * row["sd"] + 1e-4, (name, row)


def test_a_torque_the_base_cannot_identify_is_reported_with_no_sd_and_held_at_zero():
    inst = instrument_from_values({**SITE, "m21": 0.1}, "inst.yaml")
    fit = {"status": "ok", "fixed_torques": ["mc2"], "torques": {**TORQUES, "mc2": 0.0},
           "torques_sd": {n: 1e-5 for n in TORQUES}}
    table = torque_table(inst, fit)
    assert table["mc2"] == {"source": "unknown", "start": 0.0, "value": 0.0, "sd": None, "identifiable": False,
                            "held_at": 0.0}
    assert table["m21"]["source"] == "nominal" and table["m21"]["start"] == 0.1 and table["m21"]["identifiable"]
    assert torque_table(inst, None)["m11"]["identifiable"] is None


def test_the_cli_json_lists_the_torques_nominal_and_unknown(rig, capsys):
    d, values = rig
    with pytest.raises(SystemExit) as exit_:
        main(["--csv", str(d / "log.csv"), "--params", str(d / "instrument.yaml"),
              "--columns", "time=time,alpha1=-outer_deg,alpha2=inner_deg", "--units", "deg", "--json"])
    assert exit_.value.code == 0
    out = json.loads(capsys.readouterr().out)
    assert out["torques_unknown"] == list(TORQUES) and out["torques_nominal"] == {}
    assert set(out["torques"]) == set(TORQUES) and out["fitted_cycle"]["status"] == "ok"
    assert out["sampling"]["gaps"] == 1


@pytest.mark.parametrize("args, words", [
    (["--csv", "log.csv"], "--csv needs --params FILE"),
    (["--params", "instrument.yaml", "--json"], "--json needs --bag or --csv"),
    (["--csv", "log.csv", "--bag", "mcap", "--params", "instrument.yaml"], "--bag and --csv: give one of them"),
    (["--bag", "mcap", "--columns", "time=t"], "--columns needs --csv"),
    (["--bag", "mcap", "--topic", "/x"], "--topic needs --params FILE"),
    (["--csv", "log.csv", "--params", "instrument.yaml", "--joints", "a,b"], "--joints reads a JointState topic"),
    (["--bag", "mcap", "--params", "instrument.yaml", "--salvage"], "--salvage reads this project's own bags"),
    (["--csv", "log.csv", "--params", "instrument.yaml", "--set", "m21=0.1"], "--set takes monitor parameters"),
    (["--csv", "log.csv", "--params", "instrument.yaml"], "no column 'alpha1'"),
    (["--bag", "mcap", "--params", "instrument.yaml", "--joints", "a,b"], "has no joints a, b"),
    (["--bag", "mcap", "--params", "instrument.yaml", "--topic", "/nope"], "no sensor_msgs/msg/JointState topic"),
    (["--csv", "log.csv", "--params", "missing.yaml", "--columns", "alpha1=outer_deg,alpha2=inner_deg"],
     "missing.yaml"),
])
def test_bad_rig_input_is_one_line_and_exit_2(rig, capsys, monkeypatch, args, words):
    d, _ = rig
    monkeypatch.chdir(d)
    err = refusal_in_one_line(main, args, capsys)
    assert words in err, err


def test_a_series_of_one_sample_is_refused(tmp_path):
    (tmp_path / "one.csv").write_text("time,alpha1,alpha2\n0,0.1,0.2\n")
    inst = instrument_from_values(SITE, "inst.yaml")
    from gyro_sim.errors import RigDataError
    with pytest.raises(RigDataError, match="1 sample.*needs at least 2"):
        analyse_series(read_csv_log(tmp_path / "one.csv"), inst)


@pytest.mark.ros
def test_the_cli_as_a_process_on_a_foreign_sqlite3_bag(rig):
    d, values = rig
    proc = subprocess.run([sys.executable, "-m", "gyro_sim.app.monitor", "--bag", str(d / "sqlite3"),
                           "--params", str(d / "instrument.yaml"), "--joints", "outer,inner", "--json"],
                          capture_output=True, text=True, timeout=300, cwd=Path(__file__).resolve().parents[1])
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    assert abs(out["fitted_cycle"]["mean_rho_deg"] - _cycle_deg(values)) < 0.1


# -- gyro_import --------------------------------------------------------------------------------

def _import(args, capsys):
    from gyro_sim.app.rig_import import main as import_main
    with pytest.raises(SystemExit) as exit_:
        import_main([str(a) for a in args])
    return exit_.value.code, capsys.readouterr()


@pytest.mark.parametrize("source, extra", [
    ("log.csv", ["--columns", "time=time,alpha1=-outer_deg,alpha2=inner_deg", "--units", "deg"]),
    ("sqlite3", ["--joints", "outer,inner"]),
])
def test_an_import_reads_back_with_rosbags_and_gives_the_sources_answer(rig, tmp_path, capsys, source, extra):
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    from gyro_monitor.session import parse_config
    from gyro_sim.app.monitor import analyse_bag

    d, values = rig
    out = tmp_path / "imported"
    code, io = _import([d / source, "--params", d / "instrument.yaml", "-o", out, *extra], capsys)
    assert code == 0, io.err
    assert "torques unknown: m11, m12, m21, m22, mc1, mc2" in io.out
    with AnyReader([out], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        topics = {c.topic: c.msgtype for c in reader.connections}
        assert topics == {"/gyro/config": "std_msgs/msg/String", "/gyro/gimbal": "sensor_msgs/msg/JointState",
                          "/clock": "rosgraph_msgs/msg/Clock"}
        msgs = [(c.topic, reader.deserialize(raw, c.msgtype)) for c, _, raw in reader.messages()]
    config = parse_config([m for t, m in msgs if t == "/gyro/config"][0].data)
    assert config["unknown_torques"] == list(TORQUES) and all(config[n] == 0.0 for n in TORQUES)
    gimbal = [m for t, m in msgs if t == "/gyro/gimbal"]
    clock = [m for t, m in msgs if t == "/clock"]
    assert len(gimbal) == len(clock) > 100 and list(gimbal[0].name) == ["alpha1", "alpha2"]
    inst = load_instrument(d / "instrument.yaml")
    how = inst.unwrapping()
    series = (read_foreign_bag(d / source, None, ("outer", "inner"), how) if source == "sqlite3" else
              read_csv_log(d / source, "time=time,alpha1=-outer_deg,alpha2=inner_deg", "deg", how))
    assert len(gimbal) == len(series)
    direct, imported = analyse_series(series, inst), analyse_bag(out)
    assert imported["verdict"] == direct["verdict"]
    for key in ("mean_rho_deg", "ci95_deg", "torques", "torques_sd"):
        assert imported["fitted_cycle"][key] == pytest.approx(direct["fitted_cycle"][key], rel=1e-10), key
    assert imported["torques_unknown"] == list(TORQUES) and imported["torques"] == direct["torques"]


def test_import_refusals(rig, tmp_path, capsys):
    d, _ = rig
    (tmp_path / "exists").mkdir()
    cases = [
        ([d / "log.csv", "--params", d / "instrument.yaml", "-o", tmp_path / "exists"], "exists already"),
        ([d / "sqlite3", "--params", d / "instrument.yaml", "--columns", "time=t", "-o", tmp_path / "a"],
         "--columns is for a CSV source"),
        ([d / "log.csv", "--params", d / "instrument.yaml", "--joints", "a,b", "-o", tmp_path / "b"],
         "--joints is for a bag source"),
        ([d / "log.csv", "--params", d / "instrument.yaml", "-o", tmp_path / "c"], "no column 'alpha1'"),
        ([d / "log.csv", "-o", tmp_path / "d"], "--params"),
    ]
    for args, words in cases:
        code, io = _import(args, capsys)
        assert code == 2 and len(io.err.strip().splitlines()) == 1 and words in io.err, (words, io.err)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["exists"]  # nothing half-written


# -- the README's worked example -----------------------------------------------------------------

REPO = Path(__file__).resolve().parents[1]


def test_the_example_log_is_what_its_script_writes_and_gives_the_readmes_numbers(tmp_path, monkeypatch):
    sys.path.insert(0, str(REPO / "scripts"))
    try:
        import make_rig_example
    finally:
        sys.path.remove(str(REPO / "scripts"))
    monkeypatch.setattr(make_rig_example, "OUT", tmp_path / "rig7_log.csv")
    make_rig_example.main()
    log = REPO / "examples" / "rig7_log.csv"
    assert (tmp_path / "rig7_log.csv").read_text() == log.read_text()
    inst = load_instrument(REPO / "examples" / "rig7_instrument.yaml")
    assert inst.torques_nominal == {"m21": 0.1} and inst.torques_unknown == ("m11", "m12", "m22", "mc1", "mc2")
    out = analyse_series(read_csv_log(log, "time=time,alpha1=-outer_deg,alpha2=inner_deg", "deg",
                                      inst.unwrapping()), inst)
    fit = out["fitted_cycle"]
    assert round(fit["mean_rho_deg"], 3) == 38.171 and [round(x, 3) for x in fit["ci95_deg"]] == [38.156, 38.185]
    assert round(_cycle_deg(resolve(make_rig_example.TRUTH)), 3) == 38.174
    assert out["values"]["judged_against"] == "fitted" and out["sampling"]["gaps"] == 1
    readme = (REPO / "README.md").read_text()
    assert "38.171° (95%: 38.156–38.185°)" in readme and "exact 38.174°" in readme

"""``gyro_plot``: every subcommand as a real subprocess, and the data each figure draws.

The figures' numbers are read back from the matplotlib ``Figure`` the plot
functions return (artists carry a ``gid`` naming what they show) and
compared with the theory modules:

* f(mu) cycle markers sit at the zeros of f (seed 000, eqs. 5.1, 7.7) to
  1e-3 in mu; the seed's Fig. 1 roots +-0.786 and Fig. 2 roots -0.801,
  -0.180, 0.180, 0.801 (test/reference.py) to 1e-3;
* the bag figure's per-revolution means are the estimator's (the offline
  monitor over the same bag), its prediction lines the theory's (reference:
  exact mean rho 38.347 deg, first order 38.181 deg for moscow_stable);
* the phase portrait's equilibria are those of seed 002's (4), its
  separatrices at the equator alpha = +-arccos(-k / Gamma w) = +-120 deg
  for the scenario k = 0.5 Gamma w (seed 002 (Tokar)'s checked case).

Bags: the example bags under ``bags/`` if present, else recorded here with
the project's BagWriter from the real model's samples on the simulator's
grid, serialized with rclpy's CDR serializer.
"""

from __future__ import annotations

import math
import os
import struct
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from rclpy.serialization import serialize_message
from reference import FIG1_MU, FIG2_INNER_MU, FIG2_OUTER_MU, MOSCOW_STABLE
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from support import scenario

from gyro_sim.model.stepper import make_stepper, sample_period_s, sample_stamp_ns
from gyro_sim.params import config_yaml
from gyro_sim.recording.writer import BagWriter
from gyro_sim.stamps import to_time

REPO = Path(__file__).resolve().parent.parent
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def record_bag(path: Path, name: str, revolutions: float) -> Path:
    """A bag as the simulator records it: /gyro/config first, then /gyro/gimbal on the sample grid."""
    values = scenario(name)
    stepper = make_stepper(values)
    dt = sample_period_s(values)
    with BagWriter(path) as bag:
        bag.add_topic("/gyro/config", "std_msgs/msg/String")
        bag.add_topic("/gyro/gimbal", "sensor_msgs/msg/JointState")
        bag.write("/gyro/config", serialize_message(String(data=config_yaml(values))), 1)
        for i in range(1, int(round(revolutions * values["samples_per_revolution"])) + 1):
            stepper.advance(dt)
            t_ns = sample_stamp_ns(i, dt)
            msg = JointState(name=list(stepper.joint_names), position=list(stepper.positions()))
            to_time(t_ns, msg.header.stamp)
            bag.write("/gyro/gimbal", serialize_message(msg), t_ns)
    return path


def _bag(tmp_path_factory, name: str, revolutions: float) -> Path:
    """The example bag bags/NAME if another engineer's recording is there, else one recorded here."""
    example = REPO / "bags" / name
    if (example / "metadata.yaml").is_file():
        return example
    return record_bag(tmp_path_factory.mktemp("bags") / name, name, revolutions)


@pytest.fixture(scope="module")
def esg_bag(tmp_path_factory) -> Path:
    return _bag(tmp_path_factory, "moscow_stable", 30)


@pytest.fixture(scope="module")
def compass_bag(tmp_path_factory) -> Path:
    return _bag(tmp_path_factory, "gyrocompass_equator_17h", 8)


def gyro_plot(*args: Any, check: bool = True) -> subprocess.CompletedProcess:
    # ROS_DOMAIN_ID=999 is refused by every DDS participant: drawing a bag must not start DDS
    env = dict(os.environ, ROS_DOMAIN_ID="999", MPLBACKEND="")
    env.pop("MPLBACKEND")
    proc = subprocess.run([sys.executable, "-m", "gyro_sim.app.plot", *map(str, args)], capture_output=True,
                          text=True, cwd=REPO, env=env, timeout=300)
    if check:
        assert proc.returncode == 0, proc.stderr
    return proc


def check_png(path: Path, max_bytes: int = 200_000) -> None:
    """A complete PNG of figure size (>= 800 x 500 px) that is small enough for the README."""
    from PIL import Image

    data = path.read_bytes()
    assert data[:8] == PNG_MAGIC
    assert data[12:16] == b"IHDR"
    width, height = struct.unpack(">II", data[16:24])
    assert 800 <= width <= 1400 and 500 <= height <= 1200, (width, height)
    assert 5_000 < len(data) < max_bytes, len(data)
    with Image.open(path) as im:
        im.verify()  # CRCs and the IEND chunk: the file is not cut off


def by_gid(fig, gid: str) -> list:
    return [a for ax in fig.axes for a in ax.get_children() if a.get_gid() == gid]


def xs_of(fig, gid: str) -> list:
    return sorted(float(x) for line in by_gid(fig, gid) for x in line.get_xdata())


def filled(line) -> bool:
    from matplotlib.colors import to_rgba

    return to_rgba(line.get_markerfacecolor()) != to_rgba("white")


# -- f(mu) ---------------------------------------------------------------------
def _closed_form_f(mu, latitude_deg, m21, m22, mc1=0.0):
    """Seed 000, eq. (5.1) / (7.7), written out here independently of the theory module."""
    s = math.sin(math.radians(latitude_deg))
    return (1 - mu ** 2) * (m21 * s + m22 * (1 - 3 * s * s) * mu) + mc1 * np.sqrt(1 - mu ** 2)


@pytest.mark.ros
def test_fmu_subprocess_and_the_cycles_it_draws(tmp_path):
    from gyro_sim.app.plot import plot_fmu
    from gyro_sim.model.stepper import esg_params
    from gyro_sim.theory import exact, first_order

    out = tmp_path / "fmu.png"
    proc = gyro_plot("fmu", "--scenario", "moscow_stable", "-o", out)
    assert proc.stdout.strip() == str(out)
    check_png(out)

    values = scenario("moscow_stable")
    fig = plot_fmu(values)
    # seed (6.2): mu* = m21 sin(phi) / (m22 (3 sin^2 phi - 1)) = 0.786 at Moscow; stable since m22 > 0 (6.4)
    s = math.sin(math.radians(55.8))
    mu_star = 0.1 * s / (0.1 * (3 * s * s - 1))
    assert xs_of(fig, "first_order_stable") == pytest.approx([mu_star], abs=1e-3)
    assert mu_star == pytest.approx(FIG1_MU, abs=1e-3)
    assert by_gid(fig, "first_order_unstable") == []
    assert all(filled(line) for line in by_gid(fig, "first_order_stable"))
    # the full model's cycle: section mu of the return map's fixed point (mean rho: reference.MOSCOW_STABLE)
    params = esg_params(values)
    ref = exact.cycles(params)
    assert len(ref) == 1 and ref[0].mean_rho_deg == pytest.approx(MOSCOW_STABLE.mean_rho_deg, abs=1e-3)
    assert xs_of(fig, "exact_stable") == pytest.approx([ref[0].section_mu], abs=1e-3)
    # the curve is eq. (5.1) at the drawn points
    (curve,) = by_gid(fig, "f")
    x, y = np.asarray(curve.get_xdata()), np.asarray(curve.get_ydata())
    assert x.min() == pytest.approx(-1.0) and x.max() == pytest.approx(1.0)
    assert np.max(np.abs(y - _closed_form_f(x, 55.8, 0.1, 0.1))) < 1e-12
    assert len(first_order.cycles(params)) == 1


def test_fmu_equatorial_marks_both_cycles_of_each_kind():
    from gyro_sim.app.plot import plot_fmu

    fig = plot_fmu(scenario("equatorial_fig2_4"))
    # the seed's Fig. 2 curve 4: unstable mu ~ 0.180, stable mu ~ 0.801
    assert xs_of(fig, "first_order_unstable") == pytest.approx([FIG2_INNER_MU], abs=1e-3)
    assert xs_of(fig, "first_order_stable") == pytest.approx([FIG2_OUTER_MU], abs=1e-3)
    assert not any(filled(line) for line in by_gid(fig, "first_order_unstable"))
    # the full model (stable mean rho 36.386 deg, reference.EQUATORIAL_FIG2_4) has the same pair, shifted
    (stable,) = xs_of(fig, "exact_stable")
    (unstable,) = xs_of(fig, "exact_unstable")
    assert unstable < stable
    assert stable == pytest.approx(math.cos(math.radians(36.375)), abs=2e-3)


# -- the seed's figures --------------------------------------------------------------
@pytest.mark.ros
def test_fig1_reproduces_the_seed(tmp_path):
    from gyro_sim.app.plot import plot_seed_figure

    out = tmp_path / "fig1.png"
    gyro_plot("fig1", "-o", out)
    check_png(out)
    fig = plot_seed_figure(1)
    # seed 000 after (6.4): m21 = m22 = 0.1 stable mu ~ 0.786; m21 = -m22 = 0.1 unstable mu ~ -0.786
    assert xs_of(fig, "curve1_stable") == pytest.approx([FIG1_MU], abs=1e-3)
    assert xs_of(fig, "curve1_unstable") == []
    assert xs_of(fig, "curve2_unstable") == pytest.approx([-FIG1_MU], abs=1e-3)
    assert xs_of(fig, "curve2_stable") == []
    for i, (m21, m22) in enumerate(((0.1, 0.1), (0.1, -0.1)), start=1):
        (curve,) = by_gid(fig, f"curve{i}")
        x = np.asarray(curve.get_xdata())
        assert np.max(np.abs(np.asarray(curve.get_ydata()) - _closed_form_f(x, 55.8, m21, m22))) < 1e-12


@pytest.mark.ros
def test_fig2_reproduces_the_seed(tmp_path):
    from gyro_sim.app.plot import plot_seed_figure

    out = tmp_path / "fig2.png"
    gyro_plot("fig2", "-o", out)
    check_png(out)
    fig = plot_seed_figure(2)
    # the seed's Fig. 2: curves 1, 2 no cycle; 3 unstable -0.801, stable -0.180; 4 unstable 0.180, stable 0.801
    expected = {1: ([], []), 2: ([], []), 3: ([-FIG2_INNER_MU], [-FIG2_OUTER_MU]),
                4: ([FIG2_OUTER_MU], [FIG2_INNER_MU])}
    torques = {1: (0.1, 0.1, 0.1), 2: (0.1, -0.1, 0.1), 3: (0.1, 0.1, -0.1), 4: (0.1, -0.1, -0.1)}
    for i, (stable, unstable) in expected.items():
        assert xs_of(fig, f"curve{i}_stable") == pytest.approx(stable, abs=1e-3), i
        assert xs_of(fig, f"curve{i}_unstable") == pytest.approx(unstable, abs=1e-3), i
        (curve,) = by_gid(fig, f"curve{i}")
        x = np.asarray(curve.get_xdata())
        y_ref = _closed_form_f(x, 55.8, *torques[i])
        assert np.max(np.abs(np.asarray(curve.get_ydata()) - y_ref)) < 1e-12, i


# -- bags ---------------------------------------------------------------------------
def _bag_figure(tmp_path: Path, bag: Path, cli: bool = True):
    """``gyro_plot bag`` writes a sound PNG (``cli``); the same figure, drawn here to look into, with
    the offline monitor's summary it was drawn from (what ``plot_bag`` does, in its two steps)."""
    from gyro_sim.app.plot import analyse_run, plot_run

    if cli:
        out = tmp_path / f"{bag.name}.png"
        gyro_plot("bag", bag, "-o", out)
        check_png(out)
    summary, trace = analyse_run(bag)
    return plot_run(summary, trace, bag.name), summary


@pytest.mark.ros
def test_bag_figure_of_the_gyroscope(tmp_path, esg_bag):
    # The PNG that gyro_plot writes of this bag is checked by test_docs_command_writes_the_readme_figures
    # (gyro_plot docs draws it with plot_bag), and ``gyro_plot bag`` itself by the gyrocompass's test:
    # one offline analysis of these 30 revolutions fewer took these tests from 54 to 38 CPU-s.
    fig, summary = _bag_figure(tmp_path, esg_bag, cli=False)
    assert summary["verdict"] == "CONVERGED"
    assert "CONVERGED" in fig.get_suptitle() and "m21 = 0.1" in fig.get_suptitle()
    # per-revolution means: one dot per complete revolution, the last is the monitor's rho_mean_deg
    dots = by_gid(fig, "revolution_means")
    assert dots, "no per-revolution means drawn"
    means = np.asarray(dots[0].get_ydata())
    assert len(means) == summary["revolutions"]
    assert means[-1] == summary["rho_mean_deg"]
    # prediction lines: first order 38.181, full model mean 38.347 deg
    (fo,) = {line.get_ydata()[0] for line in by_gid(fig, "first_order_stable")}
    (ex,) = {line.get_ydata()[0] for line in by_gid(fig, "exact_stable")}
    assert fo == pytest.approx(MOSCOW_STABLE.first_order_rho_deg, abs=1e-3)
    assert ex == pytest.approx(MOSCOW_STABLE.mean_rho_deg, abs=1e-3)
    (data_only,) = {line.get_ydata()[0] for line in by_gid(fig, "data_only")}
    assert data_only == pytest.approx(ex, abs=0.01)
    # rho(t): every sample, starting near rho0 = 60 deg (first sample one step after the start)
    (rho,) = by_gid(fig, "rho")
    t = np.asarray(rho.get_xdata())
    assert len(t) == summary["samples_recorded"]
    assert np.asarray(rho.get_ydata())[0] == pytest.approx(60.0, abs=1.0)
    # x in sidereal days: the last sample is at revolutions / samples_per_revolution ...
    assert t[-1] == pytest.approx(summary["samples_published"] / 360.0, rel=1e-9)
    # the log-log panel of the fit's residuals: each angle's Allan deviation at its taus (issue 20)
    for i in (1, 2):
        (adev,) = by_gid(fig, f"adev{i}")
        expected = summary["fitted_cycle"]["residual_adev"][i - 1]
        assert list(adev.get_xdata()) == expected["tau_s"]
        assert list(adev.get_ydata()) == expected["adev_rad"]
        assert adev.axes.get_xscale() == "log" and adev.axes.get_yscale() == "log"


def _bag_positions(path: Path):
    from rclpy.serialization import deserialize_message

    from gyro_sim.recording.reader import open_bag

    with open_bag(path) as bag:
        return np.array([deserialize_message(m.data, JointState).position for m in bag.messages(["/gyro/gimbal"])])


@pytest.mark.ros
def test_bag_figure_of_the_gyrocompass(tmp_path, compass_bag):
    fig, _summary = _bag_figure(tmp_path, compass_bag)
    pos = _bag_positions(compass_bag)
    (alpha,) = by_gid(fig, "alpha")
    (beta,) = by_gid(fig, "beta")
    assert np.array_equal(np.asarray(alpha.get_ydata()), np.degrees(pos[:, 0]))
    assert np.array_equal(np.asarray(beta.get_ydata()), np.degrees(pos[:, 1]))
    # seed 002 (4): the start (150, 20) deg is in the south basin; south is (180, 0)
    (att_a,) = by_gid(fig, "attractor_alpha")
    (att_b,) = by_gid(fig, "attractor_beta")
    assert att_a.get_ydata()[0] == pytest.approx(180.0, abs=1e-9)
    assert att_b.get_ydata()[0] == pytest.approx(0.0, abs=1e-9)
    (dist,) = by_gid(fig, "distance")
    d = np.asarray(dist.get_ydata())
    # the angle between the spin axis and south's (180, 0), spherical law of cosines, to 1e-6 deg
    # where it is well conditioned (above 0.1 deg)
    cos_d = -np.cos(pos[:, 1]) * np.cos(pos[:, 0])
    ref = np.degrees(np.arccos(np.clip(cos_d, -1.0, 1.0)))
    big = ref > 0.1
    assert big.sum() > 50
    assert np.max(np.abs(d[big] - ref[big])) < 1e-6
    assert d[-1] < 0.05
    assert "south" in fig.get_suptitle()


# -- the phase portrait ------------------------------------------------------------------
@pytest.mark.ros
def test_phase_portrait_at_the_equator(tmp_path, compass_bag):
    from gyro_sim.app.plot import plot_phase

    out = tmp_path / "phase.png"
    gyro_plot("phase", "--scenario", "gyrocompass_equator_17h", "--bag", compass_bag, "-o", out)
    check_png(out)
    fig = plot_phase(scenario("gyrocompass_equator_17h"), bag_dir=compass_bag)
    # seed 002 (4), (11) (k = 0.5 Gamma w, h = Gamma w): north (0, 0) and south (180, 0) stable,
    # south drawn at +180 and -180 as in seed 002's Fig. 5; saddles (120, -60) and (-120, 60)
    (stable,) = by_gid(fig, "equilibria_stable")
    got = sorted(zip(np.round(stable.get_xdata(), 6), np.round(stable.get_ydata(), 6)))
    assert got == [(-180.0, 0.0), (0.0, 0.0), (180.0, 0.0)]
    (saddles,) = by_gid(fig, "equilibria_saddle")
    got = sorted(zip(saddles.get_xdata(), saddles.get_ydata()))
    assert got == [pytest.approx((-120.0, 60.0), abs=1e-6), pytest.approx((120.0, -60.0), abs=1e-6)]
    assert by_gid(fig, "equilibria_unstable") == []
    # separatrices: the great circles alpha = +-arccos(-k / Gamma w) = +-120 deg
    seps = sorted(line.get_xdata()[0] for line in by_gid(fig, "separatrix"))
    assert seps == pytest.approx([-120.0, 120.0], abs=1e-9)
    # they are invariant: no trajectory of the field crosses them (integrated with the model)
    for line in by_gid(fig, "trajectory") + by_gid(fig, "start_trajectory"):
        a = np.asarray(line.get_xdata(), dtype=float)
        a = a[np.isfinite(a)]
        inside = np.abs(a) < 120.0
        assert inside.all() or not inside.any(), "a trajectory crossed a separatrix"
    # the configured start (150, 20) deg ends at south
    (start,) = by_gid(fig, "start_trajectory")
    assert abs(start.get_xdata()[-1]) == pytest.approx(180.0, abs=0.6)
    # the recorded run is drawn as recorded (alpha wrapped to (-180, 180])
    (rec,) = by_gid(fig, "bag_trajectory")
    pos = _bag_positions(compass_bag)
    b = np.asarray(rec.get_ydata())
    assert np.array_equal(b[np.isfinite(b)], np.degrees(pos[:, 1]))


def test_traced_separatrices_are_the_seeds_great_circles_at_the_equator():
    """The backward-integrated stable manifolds used off the equator, checked where seed 002 has them in closed form."""
    from gyro_sim.model.gyrocompass import compass_params
    from gyro_sim.theory.compass_equilibria import separatrix_alpha
    from gyro_sim.theory.compass_phase import saddle_separatrices

    p = compass_params(scenario("gyrocompass_equator_17h"))
    a_sep = separatrix_alpha(p)
    branches = saddle_separatrices(p)
    assert len(branches) == 4  # two saddles, two branches each
    for path in branches:
        assert len(path) > 10
        assert np.max(np.abs(np.abs(path[:, 0]) - a_sep)) < 1e-6
        assert np.max(np.abs(path[:, 1])) > math.radians(85.0)  # traced out to the vertical


@pytest.mark.ros
def test_phase_portrait_off_the_equator_zooms_on_a_short_period_compass(tmp_path):
    from gyro_sim.app.plot import plot_phase

    out = tmp_path / "phase.png"
    gyro_plot("phase", "--scenario", "gyrocompass_normal", "-o", out)
    check_png(out)
    fig = plot_phase(scenario("gyrocompass_normal"))
    # gyrocompass_normal.yaml: north stable at (-2.786, 0.092) deg, south a saddle (k >> Gamma w')
    (north,) = by_gid(fig, "equilibria_stable")
    assert (north.get_xdata()[0], north.get_ydata()[0]) == pytest.approx((-2.786, 0.092), abs=1e-3)
    assert len(by_gid(fig, "equilibria_saddle")) == 1
    assert len(by_gid(fig, "separatrix")) == 2  # the saddle's two branches, traced
    lo, hi = fig.axes[0].get_ylim()
    assert hi == -lo and 1.0 <= hi <= 10.0  # beta stays within a few degrees: the window follows it


# -- the README's figures -----------------------------------------------------------------
@pytest.mark.ros
def test_docs_command_writes_the_readme_figures(tmp_path, esg_bag):
    from gyro_sim.app.plot import DOCS_FIGURES

    proc = gyro_plot("docs", "-d", tmp_path / "figures", "--bag", esg_bag)
    written = [Path(line) for line in proc.stdout.split()]
    assert [p.name for p in written] == list(DOCS_FIGURES)
    for path in written:
        check_png(path)


# -- refusals: one line, exit 2 ---------------------------------------------------------------
@pytest.mark.parametrize("args, message", [
    (["fmu", "--scenario", "gyrocompass_normal", "-o", "{tmp}/x.png"], "not model 'gyrocompass'"),
    (["phase", "--scenario", "moscow_stable", "-o", "{tmp}/x.png"], "not model 'esg'"),
    (["fmu", "--scenario", "no_such_scenario", "-o", "{tmp}/x.png"], "no_such_scenario"),
    (["bag", "{tmp}/no_bag", "-o", "{tmp}/x.png"], "no such bag"),
    (["fig1", "-o", "{tmp}/x.pdf"], "must be a .png file"),
    (["fig1", "-o", "{tmp}/no_dir/x.png"], "no such directory"),
    (["fig3", "-o", "{tmp}/x.png"], "invalid choice"),
    (["fig1"], "-o/--output"),
    ([], "COMMAND"),
    (["docs", "-d", "{tmp}/d", "--bag", "{tmp}/no_bag"], "no such bag"),
])
@pytest.mark.ros
def test_refusals_are_one_line_and_exit_2(tmp_path, args, message):
    proc = gyro_plot(*[a.format(tmp=tmp_path) for a in args], check=False)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("gyro_plot"), proc.stderr
    assert message in lines[0]
    assert not list(tmp_path.glob("**/*.png"))


@pytest.mark.ros
def test_a_bag_of_the_wrong_model_for_phase(tmp_path, esg_bag):
    proc = gyro_plot("phase", "--bag", esg_bag, "-o", tmp_path / "x.png", check=False)
    assert proc.returncode == 2
    assert "not of the gyrocompass" in proc.stderr and len(proc.stderr.strip().splitlines()) == 1


@pytest.mark.ros
def test_help_lists_every_subcommand():
    out = gyro_plot("--help").stdout
    for command in ("fmu", "fig1", "fig2", "bag", "phase", "docs"):
        assert command in out

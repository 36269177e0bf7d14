"""``gyro_stack``: the main job — simulator, monitor and recorder in one process.

The three nodes run in one executor (ros2/examples' composed pattern).
They hand each other their messages directly (:mod:`gyro_sim.ros.local`, what
rclcpp's intra-process communication does), and every topic still goes out
over DDS, where other processes' subscribers see it as they would see the
separate executables' (and an acknowledging one, say a second recorder,
is waited for as ``gyro_sim.flow_control`` says).  The run ends when the verdict
settles (CONVERGED held, or DIVERGING / NO_CYCLE / GIMBAL_LOCK held for
``hold_revolutions`` revolutions) or after ``--revolutions``; then the
bag is closed, a figure is drawn, and a table (or JSON) is printed.
"""

from __future__ import annotations

import json
import math
import sys
import time
from datetime import datetime
from pathlib import Path
from typing import Any, Callable, Dict, List, Optional, Sequence, TextIO, Tuple

from gyro_monitor.residual_noise import noise_terms_text
from gyro_monitor.verdict import SETTLED_STATES, Z95, Held, settled
from gyro_sim.cli import ArgumentParser, add_scenario_args, json_safe, params_path, ros_args_split, run, stop_signals
from gyro_sim.errors import GyroSimError, ParamsError
from gyro_sim.flow_control.shortfall import short_error
from gyro_sim.params import SIM_NODE, load_params_file, resolve
from gyro_sim.ros.spinning import spin_until_done, teardown
from gyro_sim.sim_cli import EXIT_SHORT

__all__ = ["main", "StackResult", "run_stack", "SETTLED_STATES", "format_table"]

DEFAULT_SCENARIO = "moscow_stable"
DEFAULT_MAX_REVOLUTIONS = 200
#: how often the run loop looks at the verdict, wall s
VERDICT_PERIOD_S = 0.05
#: The fitted cycle's worker in lockstep, this many revolutions behind (gyro_monitor.background):
#: the run ends when the verdict settles, and with the worker's newest fit, whichever that was,
#: when it settled depended on the machine's load (moscow_realistic_noisy: CONVERGED after 222
#: revolutions, or INCONCLUSIVE much later, in a loaded test run).  Every 4th revolution is
#: refitted, beside the next 4 (a refit costs about as much CPU as 4 revolutions at full speed).
FIT_LAG_REVOLUTIONS = 4


def _parser() -> ArgumentParser:
    p = ArgumentParser(
        prog="gyro_stack",
        description="Run simulator + monitor + recorder for a scenario until the verdict settles; "
                    "print the verdict table (or JSON), write the bag and a figure.")
    add_scenario_args(p, default=DEFAULT_SCENARIO)
    p.add_argument("--revolutions", type=int, metavar="N", default=None,
                   help=f"stop after N revolutions at most (default: the scenario's, else {DEFAULT_MAX_REVOLUTIONS})")
    p.add_argument("-o", "--output", type=Path, metavar="DIR", default=None,
                   help="bag directory to write (default: runs/SCENARIO_YYYYmmdd_HHMMSS; must not exist)")
    p.add_argument("--no-bag", action="store_true", help="do not record (no recorder node)")
    p.add_argument("--no-plot", action="store_true", help="do not draw the run's figure")
    p.add_argument("--json", action="store_true", help="print the result as JSON (keys: docs/outputs.md)")
    p.add_argument("--quiet", action="store_true", help="no progress output")
    p.add_argument("--set", metavar="NAME=VALUE", action="append", default=[],
                   help="override one simulator or monitor parameter, e.g. --set m21=0.05 (repeatable)")
    p.add_argument("--namespace", metavar="NS", default=None,
                   help="run the instrument in namespace NS (its topics under /NS/gyro/, its nodes /NS/gyro_sim, ...)")
    p.add_argument("--foxglove", metavar="[HOST:]PORT", default=None,
                   help="serve the run live to Foxglove over its WebSocket protocol (host 127.0.0.1 unless given; "
                        "port 0: any free one); use a --set real_time_factor=... to watch it")
    return p


class Progress:
    """A one-line bar on a terminal, plain lines every few seconds elsewhere."""

    def __init__(self, stream: TextIO, total: int, enabled: bool = True):
        self.stream, self.total, self.enabled = stream, total, enabled
        self.tty = enabled and stream.isatty()
        self._last = 0.0

    def update(self, revolutions: int, rho_mean_deg: Optional[float], verdict: str, final: bool = False) -> None:
        if not self.enabled:
            return
        now = time.monotonic()
        mean = "   --   " if rho_mean_deg is None else f"{rho_mean_deg:8.4f}"
        if self.tty:
            if not final and now - self._last < 0.1:
                return
            width = 30
            filled = int(width * min(1.0, revolutions / max(1, self.total)))
            bar = "#" * filled + "." * (width - filled)
            self.stream.write(f"\r[{bar}] rev {revolutions:4d}/{self.total}  mean rho {mean} deg  {verdict:<12}")
            if final:
                self.stream.write("\n")
        else:
            if not final and now - self._last < 2.0:
                return
            self.stream.write(f"gyro_stack: revolution {revolutions}/{self.total}, mean rho {mean.strip()} deg, "
                              f"{verdict}\n")
        self.stream.flush()
        self._last = now


StackResult = Dict[str, Any]


def run_stack(values: Dict[str, Any], monitor_options: Dict[str, Any], bag: Optional[Path],
              max_revolutions: int, progress: Optional[Progress] = None,
              ros_args: Sequence[str] = (), foxglove: Optional[Tuple[str, int]] = None,
              announce: Optional[TextIO] = None, observe: Optional[Callable[..., None]] = None) -> StackResult:
    """Run the three nodes in one executor; return the result keys (docs/outputs.md).

    ``foxglove``: (host, port) to serve the run on (:mod:`gyro_sim.ros.live_view`);
    its address goes to ``announce``.  ``observe``: the monitor session's observer of
    every sample it takes (a :class:`gyro_sim.app.plot.RunTrace` for the run's figure)."""
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    from gyro_sim.recording.writer import BagWriter

    writer = BagWriter(bag) if bag is not None else None  # refuses an existing directory before DDS starts
    sim_values = dict(values, revolutions=max_revolutions)
    with stop_signals() as stop:
        rclpy.init(args=["gyro_stack", *ros_args], signal_handler_options=SignalHandlerOptions.NO)
        return _run_nodes(sim_values, monitor_options, writer, bag, progress, stop, foxglove, announce, observe)


def _run_nodes(sim_values: Dict[str, Any], monitor_options: Dict[str, Any], writer: Any, bag: Optional[Path],
               progress: Optional[Progress], stop: List[int], foxglove: Optional[Tuple[str, int]] = None,
               announce: Optional[TextIO] = None, observe: Optional[Callable[..., None]] = None) -> StackResult:
    from rclpy.parameter import Parameter

    from gyro_sim.ros.local import LocalBus
    from gyro_sim.ros.monitor_node import GyroMonitorNode
    from gyro_sim.ros.sim_node import GyroSimNode
    from gyro_sim.topics import CONE_ANGLE_MEAN, GIMBAL

    nodes: List[Any] = []
    bus = LocalBus()
    view = None
    t0 = time.monotonic()
    try:
        sim = GyroSimNode(bus, parameter_overrides=[Parameter(k, value=v) for k, v in sim_values.items()])
        nodes.append(sim)
        gimbal_topic = sim.resolve_topic_name(GIMBAL.name)
        # The monitor's stamps come from the samples and its timers are wall-clock:
        # it needs no /clock of its own.
        monitor = GyroMonitorNode(bus, fit_lag=FIT_LAG_REVOLUTIONS, observe=observe, parameter_overrides=[
            Parameter("use_sim_time", value=False)] + [
            Parameter(k, value=v) for k, v in monitor_options.items()])
        nodes.append(monitor)
        recorder = None
        if writer is not None:
            from gyro_sim.ros.record_node import Recorder

            recorder = Recorder(writer, bus=bus)
            nodes.append(recorder)
        if foxglove is not None:
            from gyro_sim.ros.live_view import LiveView

            view = LiveView(bus, sim, *foxglove)
            if announce is not None:
                announce.write(f"gyro_stack: Foxglove live view on {view.url}"
                               + (f" (open {view.app_url()})" if view.app_url() else "") + "\n")
                announce.flush()
        hold = int(monitor.options.get("hold_revolutions", 3))
        held = Held()
        checked = [0.0]  # wall time of the last look

        def look(decide: bool) -> None:
            """Progress; with ``decide``, the end of the run once the verdict settles."""
            est = monitor.estimator
            state, revs = est.state, est.revolutions  # the state alone: a verdict's values are not free
            if progress is not None:
                rho = est.verdict().values.get("rho_mean_deg")
                progress.update(revs, rho if isinstance(rho, float) else None, state)
            if decide and sim.limit is not None and sim.published < sim.limit and settled(
                    held, state, revs, hold):
                sim.request_stop()

        # Each revolution's mean comes in the same call as its last sample, and only there is the
        # stop rule applied: the run ends on the sample that settles the verdict, the same one every
        # time (and the one gyro_sweep's headless run ends on).  Applied at wall-clock moments too, a
        # state entered within a revolution (with sensor noise, DIVERGING) started its hold there,
        # and the same params file stopped after 4 or 5 revolutions from run to run.
        bus.subscribe(monitor, CONE_ANGLE_MEAN.name, lambda _mean: look(True))

        def each() -> None:
            """Between callbacks, at most every VERDICT_PERIOD_S (a verdict is not free; samples
            are): a failed recording, and progress within a revolution."""
            if recorder is not None and recorder.error is not None:
                raise GyroSimError(f"recording failed: {recorder.error}")
            if view is not None:
                view.apply_pending()
            now = time.monotonic()
            if monitor.estimator is not None and now - checked[0] >= VERDICT_PERIOD_S:
                checked[0] = now
                look(False)

        # SIGINT/SIGTERM: the simulator stops and drains; the bag and the table are still written
        spin_until_done(nodes, sim.finished.done, stop, on_stop=sim.request_stop, each=each)
        # the monitor and the recorder took every sample as it was published
        wall_s = time.monotonic() - t0
        if monitor.estimator is None:
            raise GyroSimError("the monitor never received the simulator's configuration")
        monitor.session.finish()  # a last fit of every sample
        summary = monitor.estimator.summary()
        if progress is not None:
            rho = summary.get("rho_mean_deg")
            progress.update(int(summary.get("revolutions") or 0), rho if isinstance(rho, float) else None,
                            summary["verdict"], final=True)
        result: StackResult = {
            "verdict": summary["verdict"],
            "converged": summary["converged"],
            "revolutions": summary["revolutions"],
            "rho_mean_deg": summary.get("rho_mean_deg"),
            "predicted": summary.get("predicted"),
            "samples_published": sim.published,
            "simulator_error": sim.error,
            # acknowledgers in other processes (a gyro_monitor or gyro_record over DDS) that missed
            # samples or were dropped (ack_timeout_s), by name; the in-process nodes need no acks
            "short_acknowledgers": dict(sim.short),
            "samples_recorded": 0,
            "bag": None,
            "message": summary.get("message"),
            "level": summary.get("level"),
            "data_only": summary.get("data_only"),
            "fitted_cycle": summary.get("fitted_cycle"),
            "identified": summary.get("identified"),
            "values": monitor.estimator.verdict().values,
            "samples_monitored": monitor.samples_received,
            "wall_s": wall_s,
            "parameters": sim.values,
        }
    finally:
        try:
            if view is not None:
                view.flush_time()
                view.stop()
            if writer is not None:
                writer.finish()  # nothing spins any more: the bag is complete before DDS goes
        finally:
            teardown(nodes)
    if writer is not None:
        result["samples_recorded"] = int(writer.counts.get(gimbal_topic, 0))
        result["bag"] = str(bag)
        result["messages_recorded"] = dict(writer.counts)
    return result


def _fmt_deg(x: Any) -> str:
    return "--" if x is None or (isinstance(x, float) and not math.isfinite(x)) else f"{x:.4f} deg"


def _interval_text(d: Dict[str, Any], rho_ci: str, q_ci: str) -> str:
    """``38.3466 deg [38.3440, 38.3492], multiplier 0.774 [0.772, 0.776]`` (95% intervals)."""
    lo, hi = d.get(rho_ci) or (math.nan, math.nan)
    qlo, qhi = d.get(q_ci) or (math.nan, math.nan)
    return (f"{_fmt_deg(d.get('mean_rho_deg'))} [{lo:.4f}, {hi:.4f}], multiplier {d.get('multiplier', math.nan):.4f} "
            f"[{qlo:.4f}, {qhi:.4f}] (95%)")


def format_table(r: StackResult) -> str:
    pred = r.get("predicted") or {}
    rows = [("verdict", f"{r['verdict']}  {r.get('message') or ''}".strip())]
    compass = "equilibria" in pred
    if compass:
        rows.append(("equilibria", ", ".join(f"({e['alpha_deg']:.2f}, {e['beta_deg']:.2f}) deg {e['kind']}"
                                             for e in pred["equilibria"]) or "none"))
    else:
        fo = (pred.get("first_order") or {}).get("cycles") or []
        ex = (pred.get("exact") or {}).get("cycles") or []
        rows.append(("first-order cycles", ", ".join(
            f"{c['rho_deg']:.3f} deg ({'stable' if c['stable'] else 'unstable'})" for c in fo) or "none"))
        rows.append(("exact cycles (mean rho)", ", ".join(
            f"{c['mean_rho_deg']:.3f} deg ({'stable' if c['stable'] else 'unstable'}, "
            f"multiplier {c['multiplier']:.3f})" for c in ex) or "none"))
    fit = r.get("fitted_cycle") or {}
    if fit:
        rows.append(("fitted cycle (full model)", _interval_text(fit, "ci95_deg", "multiplier_ci95")
                     if fit.get("status") == "ok" else f"{fit.get('status')}: {fit.get('message')}"))
        if fit.get("status") in ("ok", "no_cycle") and fit.get("noise_rad") is not None:
            torques = ", ".join(f"{k} = {v:.5f} ± {Z95 * fit['torques_sd'].get(k, 0.0):.5f}"
                                for k, v in fit.get("torques", {}).items())
            rows.append(("fitted torques (95%)", torques))
            rows.append(("fitted noise, bias", f"{fit['noise_rad']:.3g} rad; "
                                               + ", ".join(f"{b:.3g}" for b in fit.get("bias_rad") or []) + " rad"))
        if fit.get("noise_terms"):
            rows.append(("residual noise (Allan, 95%)", noise_terms_text(fit["noise_terms"])))
    d = r.get("data_only") or {}
    if d:
        rows.append(("data-only prediction", _interval_text(d, "mean_rho_ci95_deg", "multiplier_ci95")
                     if d.get("status") == "ok" else f"{d.get('status')}: {d.get('message')}"))
    eta = (r.get("values") or {}).get("eta_revolutions")
    if eta is not None and r.get("verdict") != "CONVERGED":
        rows.append(("within tolerance in", f"about {math.ceil(eta)} more revolutions (fitted multiplier)"))
    rows.append(("mean distance to the attractor" if compass else "measured mean rho",
                 _fmt_deg(r.get("rho_mean_deg"))))
    ident = r.get("identified") or {}
    if ident.get("torques"):
        cycles = ", ".join(f"{c['rho_deg']:.3f} deg" for c in ident.get("cycles") or []) or "none"
        rows.append(("identified torques (first order)", ", ".join(
            f"{k} = {v:.5f}" for k, v in ident["torques"].items()) + f"; residual {ident['residual']:.2g}; "
            f"their cycle {cycles}"))
    rows.append(("revolutions", str(r["revolutions"])))
    rows.append(("samples published / monitored / recorded",
                 f"{r['samples_published']} / {r.get('samples_monitored', '--')} / {r['samples_recorded']}"))
    for name, gap in (r.get("short_acknowledgers") or {}).items():
        rows.append((f"short: {name}", f"{gap['short']} of {gap['expected']} samples"
                     + (f" (dropped: {gap['dropped']})" if gap.get("dropped") else "")))
    rows.append(("bag", r.get("bag") or "(not recorded)"))
    if r.get("figure"):
        rows.append(("figure", r["figure"]))
    rows.append(("wall time", f"{r.get('wall_s', 0.0):.1f} s"))
    width = max(len(k) for k, _ in rows)
    return "\n".join(f"{k:<{width}}  {v}" for k, v in rows)


def main(argv: Optional[Sequence[str]] = None) -> None:
    argv = list(sys.argv[1:] if argv is None else argv)
    own, ros = ros_args_split(argv)
    parser = _parser()
    args = parser.parse_args(own)

    def body() -> int:
        with stop_signals(restore=False):  # a signal after the run must not kill the figure and table
            return _main_body(args, ros)

    run(parser.prog, body)


def _main_body(args, ros: Sequence[str]) -> int:
    from gyro_monitor.params import MONITOR_NODE, MONITOR_PARAMS
    from gyro_sim.app.monitor import parse_settings

    path = params_path(args)
    overrides = load_params_file(path, SIM_NODE) if path else {}
    monitor_options = load_params_file(path, MONITOR_NODE, MONITOR_PARAMS) if path else {}
    set_options, set_values = parse_settings(args.set)
    overrides.update(set_values)
    monitor_options.update(set_options)
    # The stack's monitor and recorder take the samples in this process (LocalBus): there
    # is nothing to discover before the first one, so no discovery wait unless asked for.
    overrides.setdefault("discovery_wait_s", 0.0)
    values = resolve(overrides)
    if args.revolutions is not None and args.revolutions <= 0:
        raise ParamsError(f"--revolutions must be a positive number of revolutions, got {args.revolutions}")
    max_revs = args.revolutions or values["revolutions"] or DEFAULT_MAX_REVOLUTIONS
    name = args.scenario or (path.stem if args.params else DEFAULT_SCENARIO)
    bag = None
    if not args.no_bag:
        bag = args.output or Path("runs") / f"{name}_{datetime.now():%Y%m%d_%H%M%S}"
        if bag.exists():
            raise ParamsError(f"{bag}: already exists; choose another --output")
        bag.parent.mkdir(parents=True, exist_ok=True)
    progress = Progress(sys.stderr, max_revs, enabled=not args.quiet)
    foxglove = None
    if args.foxglove is not None:
        from gyro_sim.ros.live_view import parse_address

        foxglove = parse_address(args.foxglove)
    namespace = "/"
    if args.namespace is not None:
        from gyro_sim.recording.instrument import normalise_namespace

        namespace = normalise_namespace(args.namespace)
        ros = [*ros, "--ros-args", "-r", f"__ns:={namespace}"]
    # The figure is drawn from what the live monitor saw (every sample it took, its estimator and
    # result: the table's numbers), not from a second, offline analysis of the bag, which took
    # longer than the run itself; gyro_plot bag draws the same figure from the bag.
    trace = None
    if bag is not None and not args.no_plot:
        from gyro_sim.app.plot import RunTrace

        trace = RunTrace()
    result = run_stack(values, monitor_options, bag, max_revs, progress, ros, foxglove, sys.stderr, observe=trace)
    if trace is not None:
        from gyro_sim.app.plot import plot_run

        trace.bag = bag  # the truth's rho(t), when the bag holds /gyro/gimbal_truth
        trace.namespace = namespace
        figure = bag.parent / f"{bag.name}.png"
        plot_run(result, trace, bag.name, figure)
        result["figure"] = str(figure)
    if args.json:
        print(json.dumps(json_safe(result), indent=2, allow_nan=False))
    else:
        print(format_table(result))
    error = short_error(result["short_acknowledgers"])
    if error:
        print(f"gyro_stack: error: {error}", file=sys.stderr)
        return EXIT_SHORT
    return 0


if __name__ == "__main__":
    main()

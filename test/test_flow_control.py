"""The flow control's rules without DDS (:mod:`gyro_sim.flow_control`): the start gate, the
acknowledgement window, pacing, the acks' format and counts, and who is short at the end.

The graph, the log and the clock are plain objects here; :mod:`gyro_sim.ros.flow` feeds the same
classes from an rclpy node (test_sim_node, test_lossless, test_start_order run them over DDS).
"""

from __future__ import annotations

from typing import Dict, List, Optional

import pytest

from gyro_sim.flow_control.counter import AckCounter
from gyro_sim.flow_control.gate import MatchWait, StartGate
from gyro_sim.flow_control.ledger import AckLedger
from gyro_sim.flow_control.pacing import Pacer
from gyro_sim.flow_control.protocol import ACK_TOPIC, ack_frame_id, parse_ack_frame_id, qualified_name
from gyro_sim.flow_control.shortfall import describe, short_error
from gyro_sim.flow_control.window import BATCH, SampleWindow

DT_S = 0.5
DT_NS = DT_S * 1e9
CLOCK, GIMBAL, AXIS = "/clock", "/gyro/gimbal", "/gyro/spin_axis"
TOPICS = [CLOCK, GIMBAL, AXIS]
MONITOR, RECORDER = "/gyro_monitor", "/gyro_record"


def stamp(i: int) -> int:
    return int(round(i * DT_NS))


class FakeClock:
    """A monotonic clock that moves only when told."""

    def __init__(self) -> None:
        self.t_ns = 5_000_000_000

    def ns(self) -> int:
        return self.t_ns

    def s(self) -> float:
        return self.t_ns / 1e9

    def advance(self, s: float) -> None:
        self.t_ns += int(round(s * 1e9))


class FakeGraph:
    """The graph as plain lists: publishers and subscribers by topic, our writers' matched counts."""

    def __init__(self) -> None:
        self.pubs: Dict[str, List[Optional[str]]] = {}
        self.subs: Dict[str, List[str]] = {}
        self.match: Dict[str, int] = {}

    def publishers(self, topic: str) -> List[Optional[str]]:
        return list(self.pubs.get(topic, []))

    def subscribers(self, topic: str) -> List[str]:
        return list(self.subs.get(topic, []))

    def matched(self, topic: str) -> int:
        return self.match.get(topic, 0)


class ListLog:
    def __init__(self) -> None:
        self.lines: List[str] = []

    def info(self, message: str) -> None:
        self.lines.append("info: " + message)

    def warning(self, message: str) -> None:
        self.lines.append("warning: " + message)

    def having(self, text: str) -> List[str]:
        return [line for line in self.lines if text in line]


@pytest.fixture
def clock() -> FakeClock:
    return FakeClock()


@pytest.fixture
def graph() -> FakeGraph:
    return FakeGraph()


@pytest.fixture
def log() -> ListLog:
    return ListLog()


def make_ledger(graph: FakeGraph, log: ListLog, clock: FakeClock, **kwargs) -> AckLedger:
    return AckLedger(graph, log, clock.ns, dt_ns=DT_NS, **kwargs)


def begun(graph: FakeGraph, log: ListLog, clock: FakeClock, *ackers: str) -> AckLedger:
    """A ledger whose run began with ``ackers`` on the graph (waited for from the first sample)."""
    ledger = make_ledger(graph, log, clock)
    graph.pubs[ACK_TOPIC] = list(ackers)
    ledger.begin()
    return ledger


def ack(ledger: AckLedger, name: str, i: int, count: Optional[int] = -1) -> None:
    """``name`` acknowledges sample ``i`` with ``count`` processed (-1: count = i; None: the bare-name format)."""
    count = i if count == -1 else count
    ledger.on_ack(name if count is None else ack_frame_id(name, count), stamp(i))


# -- the acks' format ------------------------------------------------------------------------------------------------

def test_an_ack_frame_id_is_name_bar_count_and_parses_back():
    assert ack_frame_id("/gyro_monitor", 42) == "/gyro_monitor|42"
    assert parse_ack_frame_id("/gyro_monitor|42") == ("/gyro_monitor", 42)
    assert parse_ack_frame_id("/ns/a|b|7") == ("/ns/a|b", 7)  # the last bar separates


def test_an_ack_without_a_count_is_the_old_format():
    assert parse_ack_frame_id("/gyro_monitor") == ("/gyro_monitor", None)
    assert parse_ack_frame_id("/odd|name") == ("/odd|name", None)  # not a count after the bar
    assert parse_ack_frame_id("/gyro_monitor|") == ("/gyro_monitor|", None)


def test_a_qualified_name_has_one_slash_in_the_root_namespace():
    assert qualified_name("/", "gyro_monitor") == "/gyro_monitor"
    assert qualified_name("/rig1", "gyro_monitor") == "/rig1/gyro_monitor"
    assert qualified_name("/rig1/", "gyro_monitor") == "/rig1/gyro_monitor"


# -- the subscriber's counter ----------------------------------------------------------------------------------------

def test_the_counter_counts_new_stamps_and_starts_over_when_they_go_back():
    counter = AckCounter(every=1000)
    for i in (1, 2, 2, 3):  # a repeated stamp is the same sample
        counter.processed(stamp(i))
    assert counter.count == 3
    counter.processed(stamp(1))  # a restarted simulator
    assert counter.count == 1
    counter.processed(stamp(9), count=7)  # a subscriber that counts itself (the recorder)
    assert counter.count == 7
    assert counter.due([1]) == (stamp(9), 7)


def test_an_ack_is_due_every_so_many_samples_and_at_a_flush_after_a_new_one():
    counter = AckCounter(every=3)
    assert counter.due([1]) == (0, 0)  # the flush timer runs from the start: "ready"
    assert [counter.processed(stamp(i)) for i in (1, 2, 3)] == [False, False, True]
    assert counter.due([1]) == (stamp(3), 3)
    assert counter.due([1]) is None  # nothing new since
    assert counter.processed(stamp(4)) is False
    assert counter.due([1]) == (stamp(4), 4)  # the timer acks the last ones too


def test_ready_is_said_once_every_subscription_has_a_publisher_and_until_a_sample_comes():
    counter = AckCounter()
    assert counter.due([0, 1]) is None  # one subscription has no publisher yet
    assert counter.due([1, 1]) == (0, 0)
    assert counter.due([1, 1]) == (0, 0)  # repeated until a sample comes
    counter.processed(stamp(1))
    assert counter.due([1, 1]) == (stamp(1), 1)
    assert counter.due([1, 1]) is None  # a sample came: no more "ready"
    assert counter.due([1, 2]) == (0, 0)  # a publisher matched anew: perhaps a new run
    assert counter.due([1, 1]) == (0, 0)  # one gone: still saying it, until a sample
    counter.processed(stamp(1))
    assert counter.due([1, 1, 1]) == (stamp(1), 1)  # a subscription more: ready again, but a sample is pending
    assert counter.due([1, 1, 1]) == (0, 0)


def test_a_counter_without_subscriptions_to_wait_for_is_ready_at_once():
    assert AckCounter().due(None) == (0, 0)


# -- the ledger: who acknowledges, who is waited for -----------------------------------------------------------------

def test_the_acknowledgers_are_the_named_ack_publishers_and_stay_a_moment_after_they_vanish(graph, log, clock):
    ledger = make_ledger(graph, log, clock)
    graph.pubs[ACK_TOPIC] = [MONITOR, None]  # one named, one not discovered by name yet
    assert ledger.ackers() == {MONITOR}
    assert log.lines == [f"info: acknowledging subscribers: {MONITOR}"]
    graph.pubs[ACK_TOPIC] = [MONITOR, RECORDER]
    clock.advance(0.05)
    assert ledger.ackers() == {MONITOR}  # the graph is asked again after graph_period_s only
    clock.advance(0.05)
    assert ledger.ackers() == {MONITOR, RECORDER}
    graph.pubs[ACK_TOPIC] = [RECORDER]  # a graph query can miss a participant for a moment
    clock.advance(0.9)
    assert ledger.ackers() == {MONITOR, RECORDER}
    clock.advance(0.2)
    assert ledger.ackers() == {RECORDER}
    assert log.lines[-1] == f"info: acknowledging subscribers: {RECORDER}"


def test_an_ack_makes_its_sender_known_before_the_graph_shows_it(graph, log, clock):
    ledger = make_ledger(graph, log, clock)
    assert ledger.ackers() == frozenset() and log.lines == []
    ack(ledger, MONITOR, 0, 0)
    clock.advance(0.1)
    assert ledger.ackers() == {MONITOR}


def test_the_slowest_is_the_least_stamp_and_nothing_acked_counts_as_zero(graph, log, clock):
    ledger = make_ledger(graph, log, clock)
    assert ledger.slowest_ns(stamp(10)) is None  # nobody to wait for
    graph.pubs[ACK_TOPIC] = [MONITOR, RECORDER]
    clock.advance(0.1)
    assert ledger.slowest_ns(stamp(10)) == 0
    ack(ledger, MONITOR, 8)
    ack(ledger, RECORDER, 5)
    assert ledger.slowest_ns(stamp(10)) == stamp(5)
    assert ledger.index(ledger.slowest_ns(stamp(10))) == 5


def test_an_ack_later_than_what_was_published_is_from_an_earlier_run(graph, log, clock):
    ledger = make_ledger(graph, log, clock)
    graph.pubs[ACK_TOPIC] = [MONITOR]
    ack(ledger, MONITOR, 500)  # the last run's
    assert ledger.slowest_ns(stamp(3)) == 0


def test_a_late_joiner_is_not_waited_for_before_its_first_ack(graph, log, clock):
    ledger = make_ledger(graph, log, clock)
    graph.pubs[ACK_TOPIC] = [MONITOR]
    ack(ledger, MONITOR, 0, 0)
    ledger.begin()
    ack(ledger, MONITOR, 40)
    graph.pubs[ACK_TOPIC] = [MONITOR, RECORDER]
    clock.advance(0.1)
    assert ledger.ackers() == {MONITOR, RECORDER}
    assert ledger.slowest_ns(stamp(40)) == stamp(40)  # the recorder has said nothing: not waited for
    ack(ledger, RECORDER, 30, 3)
    assert ledger.slowest_ns(stamp(40)) == stamp(30)


def test_the_ready_check_needs_every_acknowledger_ready_reading_and_every_reader_matched(graph, log, clock):
    ledger = make_ledger(graph, log, clock)
    graph.pubs[ACK_TOPIC] = [MONITOR]
    graph.subs = {GIMBAL: [MONITOR], CLOCK: ["/echo"]}
    graph.match = {GIMBAL: 1}
    assert not ledger.ready(TOPICS)  # the monitor has not said "ready"
    ack(ledger, MONITOR, 0, 0)
    assert not ledger.ready(TOPICS)  # /echo on /clock is not matched by our writer
    assert ledger.ready(TOPICS, every_reader=False)  # (a plain reader that never matches)
    graph.match[CLOCK] = 1
    assert ledger.ready(TOPICS)
    assert not ledger.ready([CLOCK, AXIS])  # the monitor reads none of these


def test_a_bare_name_acknowledger_never_says_ready_but_its_acks_count(graph, log, clock):
    ledger = make_ledger(graph, log, clock)
    graph.pubs[ACK_TOPIC] = ["/old"]
    graph.subs, graph.match = {GIMBAL: ["/old"]}, {GIMBAL: 1}
    assert not ledger.ready(TOPICS)
    ack(ledger, "/old", 4, None)
    assert ledger.ready(TOPICS) and ledger.slowest_ns(stamp(9)) == stamp(4)


# -- the ledger: holding back, dropping, taking back -----------------------------------------------------------------

def test_who_holds_the_run_is_named_once_per_wait_after_report_after_s(graph, log, clock):
    ledger = make_ledger(graph, log, clock)
    graph.pubs[ACK_TOPIC] = [MONITOR]
    ack(ledger, MONITOR, 10)
    for _ in range(3):
        ledger.hold(stamp(11), stamp(15))
        clock.advance(0.6)
    waiting = log.having("waiting for acknowledgements")
    assert waiting == [f"info: waiting for acknowledgements at sample 15 from: {MONITOR} (acked sample 10)"]
    ack(ledger, MONITOR, 11)
    ledger.hold(stamp(11), stamp(15))  # nobody holds it now: a next freeze is named again
    ack(ledger, MONITOR, 12)
    for _ in range(3):
        ledger.hold(stamp(13), stamp(16))
        clock.advance(0.6)
    assert len(log.having("waiting for acknowledgements")) == 2
    assert not log.having("dropping")  # timeout_s 0: waited for as long as it is on the graph


def test_one_silent_for_timeout_s_is_dropped_and_its_next_ack_takes_it_back(graph, log, clock):
    ledger = make_ledger(graph, log, clock, timeout_s=2.0)
    graph.pubs[ACK_TOPIC] = [MONITOR, RECORDER]
    ack(ledger, MONITOR, 0, 0)
    ack(ledger, RECORDER, 0, 0)
    ledger.begin()
    ack(ledger, MONITOR, 10)
    ack(ledger, RECORDER, 20)
    ledger.hold(stamp(11), stamp(20))
    clock.advance(1.9)
    ack(ledger, RECORDER, 20)  # the same ack again is no progress
    ledger.hold(stamp(11), stamp(20))
    assert ledger.dropped() == []
    clock.advance(0.1)
    ledger.hold(stamp(11), stamp(20))
    assert ledger.dropped() == [MONITOR]
    assert log.having("dropping") == [
        f"warning: dropping {MONITOR}: no acknowledgement for 2 s at sample 20 (acked sample 10); going on without it"]
    assert ledger.slowest_ns(stamp(20)) == stamp(20)  # the run goes on without it
    ack(ledger, MONITOR, 12)
    assert ledger.dropped() == []
    assert log.lines[-1] == f"warning: {MONITOR} acknowledges again (sample 12): waited for from now on"
    assert ledger.slowest_ns(stamp(20)) == stamp(12)
    gap = ledger.short(20)[MONITOR]
    assert gap == {"short": 8, "processed": 12, "expected": 20, "acked": 12,
                   "dropped": "no acknowledgement for 2 s at sample 20, taken back at sample 12"}


# -- the ledger: who is short at the end -----------------------------------------------------------------------------

def test_an_acknowledger_is_short_by_what_its_count_lacks(graph, log, clock):
    ledger = begun(graph, log, clock, MONITOR, RECORDER)
    ack(ledger, MONITOR, 100)
    ack(ledger, RECORDER, 100, 97)  # acked the last sample, but lost three on the way
    assert ledger.short(100) == {RECORDER: {"short": 3, "processed": 97, "expected": 100, "acked": 100,
                                            "dropped": None}}


def test_a_founding_acknowledger_that_never_acked_is_short_of_everything(graph, log, clock):
    ledger = make_ledger(graph, log, clock)
    graph.pubs[ACK_TOPIC] = [MONITOR]
    ack(ledger, MONITOR, 0, 0)
    ledger.begin()
    assert ledger.short(50) == {MONITOR: {"short": 50, "processed": 0, "expected": 50, "acked": 0,
                                          "dropped": None}}
    assert make_ledger(graph, log, clock).short(50) == {}  # one never heard of is not part of the run


def test_the_old_format_is_judged_by_its_last_stamp(graph, log, clock):
    ledger = begun(graph, log, clock, "/old")
    ack(ledger, "/old", 100, None)
    assert ledger.short(100) == {}
    ack(ledger, "/old", 90, None)
    assert ledger.short(100)["/old"]["short"] == 10


def test_a_late_joiner_is_judged_from_its_first_ack_of_the_sample_published_when_it_came(graph, log, clock):
    ledger = begun(graph, log, clock, MONITOR)
    ack(ledger, MONITOR, 100)
    assert ledger.slowest_ns(stamp(100)) == stamp(100)  # sample 100 is out: the mark of one that acks now
    ack(ledger, RECORDER, 98, 5)  # queued before it was waited for: may have been overwritten
    ack(ledger, RECORDER, 101, 8)  # its span starts here
    ack(ledger, MONITOR, 110)
    ack(ledger, RECORDER, 110, 17)
    assert ledger.short(110) == {}
    ack(ledger, RECORDER, 110, 15)
    assert ledger.short(110)[RECORDER] == {"short": 2, "processed": 7, "expected": 9, "acked": 110,
                                           "dropped": None}


def test_a_late_joiners_span_starts_at_its_mark_when_its_first_ack_names_it(graph, log, clock):
    ledger = begun(graph, log, clock, MONITOR)
    ledger.slowest_ns(stamp(100))
    ack(ledger, RECORDER, 100, 6)
    ack(ledger, RECORDER, 104, 10)
    assert ledger.short(104) == {}
    ack(ledger, RECORDER, 104, 9)  # one of 101..104 lost
    assert ledger.short(104)[RECORDER] == {"short": 1, "processed": 3, "expected": 4, "acked": 104, "dropped": None}


def test_a_late_joiner_that_never_reached_its_mark_is_judged_by_stamp_from_the_mark(graph, log, clock):
    ledger = begun(graph, log, clock, MONITOR)
    ledger.slowest_ns(stamp(100))
    ack(ledger, RECORDER, 97, 4)
    assert ledger.short(120)[RECORDER] == {"short": 20, "processed": 0, "expected": 20, "acked": 97,
                                           "dropped": None}


def test_samples_dropped_by_the_sensor_are_lacked_by_nobody(graph, log, clock):
    ledger = begun(graph, log, clock, MONITOR)
    ack(ledger, MONITOR, 10, 8)  # 8 of 10 went out on /gyro/gimbal
    assert ledger.short(10, measured=lambda i: i - (i >= 4) - (i >= 7)) == {}
    assert ledger.short(10)[MONITOR]["short"] == 2


def test_the_report_lines_and_the_one_line_error():
    short = {"/a": {"short": 3, "processed": 97, "expected": 100, "acked": 100, "dropped": None},
             "/b": {"short": 0, "processed": 50, "expected": 50, "acked": 50, "dropped": "no acknowledgement"}}
    assert describe("/a", short["/a"]) == "/a is short by 3 of 100 samples (processed 97, acked up to sample 100)"
    assert describe("/b", short["/b"]) == ("/b processed every sample after all (processed 50, acked up to sample "
                                           "50; dropped: no acknowledgement)")
    assert short_error(short) == "acknowledging subscribers short: /a (3 of 100 samples)"  # /b caught up
    assert short_error({"/b": short["/b"]}) is None and short_error({}) is None


# -- the window -------------------------------------------------------------------------------------------------------

def window_with_monitor(graph, log, clock, window: int = 5) -> SampleWindow:
    return SampleWindow(begun(graph, log, clock, MONITOR), window, DT_S)


def send(win: SampleWindow, n: int, measured: bool = True) -> None:
    for _ in range(n):
        win.sent(measured)


def test_without_acknowledgers_a_batch_may_go_out(graph, log, clock):
    win = SampleWindow(make_ledger(graph, log, clock), 5, DT_S)
    assert win.allowed() == BATCH
    assert win.drained()
    assert SampleWindow(make_ledger(graph, log, clock), 5, DT_S, batch=7).allowed() == 7


def test_the_window_runs_window_samples_past_the_slowest_ack(graph, log, clock):
    win = window_with_monitor(graph, log, clock)
    assert win.stamp_ns(3) == stamp(3) and win.sent(True) == 1
    assert win.allowed() == 4  # nothing acked: samples 1..5 only
    send(win, 9)
    ack(win.ledger, MONITOR, 7)
    assert win.published == 10 and win.allowed() == 2
    big = window_with_monitor(graph, log, clock, window=200)
    assert big.allowed() == BATCH  # a batch at a time


def test_a_full_window_holds_the_run_for_the_oldest_unacked_sample(graph, log, clock):
    win = window_with_monitor(graph, log, clock)
    send(win, 15)
    ack(win.ledger, MONITOR, 10)
    assert win.allowed() == 0
    clock.advance(1.0)
    assert win.allowed() == 0
    assert log.having("waiting for acknowledgements") == [
        f"info: waiting for acknowledgements at sample 15 from: {MONITOR} (acked sample 10)"]
    ack(win.ledger, MONITOR, 11)  # 15 - 5 + 1: what it waits for
    assert win.allowed() == 1


def test_samples_dropped_from_the_gimbal_topic_do_not_hold_the_run(graph, log, clock):
    win = window_with_monitor(graph, log, clock)
    send(win, 10)
    send(win, 8, measured=False)  # the sensor dropped 11..18: no ack can name them
    assert win.last_measured == 10 and win.published == 18
    ack(win.ledger, MONITOR, 9)
    assert win.allowed() == 0
    ack(win.ledger, MONITOR, 10)  # it has every sample that went out on /gyro/gimbal
    assert win.allowed() == 5
    assert win.measured_upto(18) == 10 and win.measured_upto(12) == 10 and win.measured_upto(9) == 9


def test_the_run_is_drained_once_every_acknowledger_has_the_last_measured_sample(graph, log, clock):
    win = window_with_monitor(graph, log, clock)
    send(win, 20)
    send(win, 2, measured=False)
    ack(win.ledger, MONITOR, 19)
    assert not win.drained()
    clock.advance(1.0)
    assert not win.drained()
    assert log.having("waiting for acknowledgements at sample 22")
    ack(win.ledger, MONITOR, 20)
    assert win.drained()
    assert win.short() == {}
    ack(win.ledger, MONITOR, 20, 19)
    assert win.short()[MONITOR]["short"] == 1  # of the 20 measured, not the 22 published


def test_a_window_below_one_sample_is_refused(graph, log, clock):
    with pytest.raises(ValueError, match="the acknowledgement window must be at least 1 sample, not 0"):
        SampleWindow(make_ledger(graph, log, clock), 0, DT_S)


# -- the start gate ---------------------------------------------------------------------------------------------------

def make_gate(graph, log, clock, discovery_wait_s: float = 2.0, wait_for_ackers: int = 0):
    ledger = make_ledger(graph, log, clock)
    gate = StartGate(ledger, graph, log, clock.s, t0_s=clock.s(), discovery_wait_s=discovery_wait_s,
                     wait_for_ackers=wait_for_ackers, acked_topic=GIMBAL)
    return ledger, gate


def test_without_subscribers_the_first_sample_waits_discovery_wait_s(graph, log, clock):
    ledger, gate = make_gate(graph, log, clock)
    assert not gate.check(TOPICS)
    clock.advance(1.9)
    assert not gate.check(TOPICS)
    assert log.lines == ["info: waiting 2 s for discovery before the first sample"]  # said once
    clock.advance(0.1)
    assert gate.check(TOPICS) and gate.open
    assert log.lines[-1] == f"info: first sample after 2.00 s: 0 acknowledging subscriber(s); matched {CLOCK} 0, " \
                            f"{GIMBAL} 0, {AXIS} 0"
    graph.pubs[ACK_TOPIC] = [MONITOR]  # open stays open
    clock.advance(0.1)
    assert gate.check(TOPICS)


def test_a_found_acknowledger_is_waited_for_until_ready_and_matched_and_then_from_the_first_sample(graph, log, clock):
    ledger, gate = make_gate(graph, log, clock)
    graph.pubs[ACK_TOPIC] = [MONITOR]
    graph.subs = {GIMBAL: [MONITOR]}
    clock.advance(5.0)
    assert not gate.check(TOPICS)  # not ready
    ack(ledger, MONITOR, 0, 0)
    assert not gate.check(TOPICS)  # ready, but our /gyro/gimbal writer has not matched its reader
    graph.match[GIMBAL] = 1
    assert gate.check(TOPICS)
    assert "1 acknowledging subscriber(s); matched /clock 0, /gyro/gimbal 1" in log.lines[-1]
    assert ledger.slowest_ns(stamp(1)) == 0  # waited for from the first sample
    ack(ledger, RECORDER, 0, 0)  # a latecomer after the start
    clock.advance(0.1)
    assert ledger.slowest_ns(stamp(1)) == 0 and ledger.short(0) == {}


def test_wait_for_ackers_opens_the_gate_as_soon_as_that_many_are_ready(graph, log, clock):
    ledger, gate = make_gate(graph, log, clock, discovery_wait_s=30.0, wait_for_ackers=2)
    assert not gate.check(TOPICS)
    assert log.lines == ["info: waiting for 2 acknowledging subscriber(s) on gyro/ack before the first sample"]
    graph.pubs[ACK_TOPIC] = [MONITOR, RECORDER]
    graph.subs = {GIMBAL: [MONITOR, RECORDER]}
    graph.match = {GIMBAL: 2}
    ack(ledger, MONITOR, 0, 0)
    clock.advance(0.1)
    assert not gate.check(TOPICS)  # one of two ready
    ack(ledger, RECORDER, 0, 0)
    assert gate.check(TOPICS)
    assert log.lines[-1].startswith("info: first sample after 0.10 s: 2 acknowledging")


def test_wait_for_ackers_holds_past_discovery_wait_s_until_the_count_is_there(graph, log, clock):
    ledger, gate = make_gate(graph, log, clock, discovery_wait_s=0.5, wait_for_ackers=1)
    clock.advance(10.0)
    assert not gate.check(TOPICS)
    graph.pubs[ACK_TOPIC], graph.subs, graph.match = [MONITOR], {GIMBAL: [MONITOR]}, {GIMBAL: 1}
    ack(ledger, MONITOR, 0, 0)
    clock.advance(0.1)
    assert gate.check(TOPICS)


def test_a_plain_subscriber_is_waited_for_for_the_grace_period_only(graph, log, clock):
    ledger, gate = make_gate(graph, log, clock, discovery_wait_s=1.0)
    graph.subs = {CLOCK: ["/echo"]}  # a probe whose reader our writer has not matched (maybe never: its QoS)
    clock.advance(1.0)
    assert not gate.check(TOPICS)
    clock.advance(0.9)
    assert not gate.check(TOPICS)
    clock.advance(0.1)  # discovery_wait_s + MATCH_GRACE_S
    assert gate.check(TOPICS)


def test_a_plain_subscriber_matched_in_the_grace_period_opens_the_gate(graph, log, clock):
    ledger, gate = make_gate(graph, log, clock, discovery_wait_s=1.0)
    graph.subs = {CLOCK: ["/echo"]}
    clock.advance(1.2)
    assert not gate.check(TOPICS)
    graph.match[CLOCK] = 1
    assert gate.check(TOPICS)
    assert log.lines[-1].endswith(f"matched {CLOCK} 1, {GIMBAL} 0, {AXIS} 0")


def test_an_ack_publisher_without_a_node_name_holds_the_gate_in_the_grace_period(graph, log, clock):
    ledger, gate = make_gate(graph, log, clock, discovery_wait_s=1.0)
    graph.pubs[ACK_TOPIC] = [None]  # its endpoint is discovered, its node's name not yet
    clock.advance(1.5)
    assert not gate.check(TOPICS)
    clock.advance(0.5)
    assert gate.check(TOPICS)  # after the grace period, only the named acknowledgers count


def test_an_acknowledgers_unmatched_reader_holds_the_gate_past_the_grace_period(graph, log, clock):
    ledger, gate = make_gate(graph, log, clock, discovery_wait_s=1.0)
    graph.pubs[ACK_TOPIC] = [RECORDER]
    graph.subs = {GIMBAL: [RECORDER], AXIS: [RECORDER, "/echo"]}
    graph.match = {GIMBAL: 1}
    ack(ledger, RECORDER, 0, 0)
    clock.advance(10.0)
    assert not gate.check(TOPICS)  # the recorder reads /gyro/spin_axis: that reader must be matched
    graph.match[AXIS] = 1  # (the probe's need not be, by now)
    assert gate.check(TOPICS)


def test_a_negative_wait_for_ackers_is_refused(graph, log, clock):
    with pytest.raises(ValueError, match="wait_for_ackers must be >= 0, not -1"):
        make_gate(graph, log, clock, wait_for_ackers=-1)


def test_a_new_writer_waits_for_its_listed_readers_or_the_timeout(graph, clock):
    wait = MatchWait(graph, clock.s, timeout_s=2.0)
    assert wait.done()  # no new writer
    truth = "/gyro/gimbal_truth"
    graph.subs[truth] = [RECORDER]
    wait.start(truth)
    assert not wait.done()
    graph.match[truth] = 1
    assert wait.done()
    graph.match[truth] = 0
    assert wait.done()  # done once: it does not wait again
    wait.start(truth)
    clock.advance(1.9)
    assert not wait.done()
    clock.advance(0.1)
    assert wait.done()  # one that never matches (e.g. transient local) does not hold the run


# -- pacing -----------------------------------------------------------------------------------------------------------

def test_unpaced_every_allowed_sample_goes_out(clock):
    pacer = Pacer(0.0, DT_S, clock.s)
    assert pacer.limit(50, 0) == 50 and pacer.factor == 0.0


def test_paced_the_samples_due_follow_the_wall_clock_from_the_first_call(clock):
    pacer = Pacer(2.0, DT_S, clock.s)  # 2 s of sim time per wall second: 4 samples of 0.5 s
    clock.advance(100.0)  # the wait before the first sample is not made up for
    assert pacer.limit(50, 0) == 0
    clock.advance(1.0)
    assert pacer.limit(50, 0) == 4
    assert pacer.limit(3, 0) == 3  # the window's limit is kept
    clock.advance(0.5)
    assert pacer.limit(50, 4) == 2
    assert pacer.limit(50, 6) == 0


def test_a_new_factor_paces_from_the_current_sample(clock):
    pacer = Pacer(2.0, DT_S, clock.s)
    pacer.limit(50, 0)
    clock.advance(10.0)
    pacer.set_factor(1.0)
    assert pacer.factor == 1.0
    assert pacer.limit(50, 7) == 0  # not the 40 of 10 s at the old factor
    clock.advance(1.0)
    assert pacer.limit(50, 7) == 2


def test_the_tick_period_is_the_slowest_paced_unless_a_look_would_have_half_a_batch_due(clock):
    assert Pacer(0.0, DT_S, clock.s).tick_period_s(0.001, 0.01, 50) == 0.001  # unpaced: the window decides
    assert Pacer(100.0, DT_S, clock.s).tick_period_s(0.001, 0.01, 50) == 0.01  # 200 samples/s: 2 per look
    # 5,000 samples/s: 25 (half a batch of 50) due every 5 ms; 100,000/s: every 1 ms at most
    assert Pacer(2500.0, DT_S, clock.s).tick_period_s(0.001, 0.01, 50) == pytest.approx(0.005)
    assert Pacer(5e4, DT_S, clock.s).tick_period_s(0.001, 0.01, 50) == 0.001
    pacer = Pacer(2.0, DT_S, clock.s)  # 4 samples/s: looked for every 10 ms, not every 250
    assert pacer.tick_period_s(0.001, 0.01, 50) == 0.01
    pacer.set_factor(0.0)
    assert pacer.tick_period_s(0.001, 0.01, 50) == 0.001


def test_samples_due_between_two_looks_go_out_at_the_second(clock):
    pacer = Pacer(100.0, DT_S, clock.s)  # 200 samples/s (DT_S = 0.5 s sim)
    assert pacer.limit(50, 0) == 0  # anchored at the first look
    clock.advance(1.25 * pacer.tick_period_s(0.001, 0.01, 50))  # a late look: 12.5 ms
    assert pacer.limit(50, 0) == 2  # the two due since, together
    clock.advance(0.01)
    assert pacer.limit(50, 2) == 2  # 4.5 due by now


def test_forget_clears_what_was_known_of_every_acknowledger(graph, log, clock):
    ledger = begun(graph, log, clock, MONITOR)
    ack(ledger, MONITOR, 30)
    ledger.forget()  # a replay starting over
    assert ledger.slowest_ns(stamp(40)) == 0  # still on the graph, founding, with nothing acked now
    assert ledger.short(40) == {}  # judged are those it has heard from


# -- per instrument (gyro_sim.flow_control.instrument) -------------------------------------------
def test_acknowledgements_cover_the_instruments_own_sample_topics_and_not_clock():
    from gyro_sim.flow_control.instrument import acknowledged_topics, counts_for_flow_control
    from gyro_sim.topics import PER_SAMPLE, full_name

    assert "/clock" in PER_SAMPLE and not counts_for_flow_control("/clock")
    assert acknowledged_topics(PER_SAMPLE, lambda t: full_name(t, "/esg1")) == {
        "/esg1/gyro/gimbal", "/esg1/gyro/gimbal_truth", "/esg1/gyro/spin_axis"}
    assert acknowledged_topics(PER_SAMPLE, full_name) == {"/gyro/gimbal", "/gyro/gimbal_truth", "/gyro/spin_axis"}


def test_a_simulator_waits_for_its_own_instruments_acknowledgers_only():
    """Two instruments on one graph: each ledger reads its own namespace's gyro/ack, so the
    second instrument's monitor, however far behind, holds back only its own simulator."""
    from gyro_sim.topics import full_name

    graph, clock = FakeGraph(), FakeClock()
    graph.pubs[full_name(ACK_TOPIC, "/esg1")] = ["/esg1/gyro_monitor"]
    graph.pubs[full_name(ACK_TOPIC, "/esg2")] = ["/esg2/gyro_monitor"]
    ledgers = {ns: AckLedger(graph, ListLog(), clock.ns, dt_ns=DT_NS, ack_topic=full_name(ACK_TOPIC, ns))
               for ns in ("/esg1", "/esg2")}
    assert ledgers["/esg1"].ackers() == {"/esg1/gyro_monitor"}
    assert ledgers["/esg2"].ackers() == {"/esg2/gyro_monitor"}
    # acks reach only the simulator of their own namespace's topic (as a DDS subscription on it would)
    ledgers["/esg1"].on_ack(ack_frame_id("/esg1/gyro_monitor", 10), stamp(10))
    ledgers["/esg2"].on_ack(ack_frame_id("/esg2/gyro_monitor", 1), stamp(1))
    assert ledgers["/esg1"].slowest_ns(stamp(10)) == stamp(10)
    assert ledgers["/esg2"].slowest_ns(stamp(10)) == stamp(1)


# -- whom the first sample waits for; the acknowledger's outputs matched before "ready" -----------
def test_a_waiting_simulator_names_an_acknowledger_not_ready_every_few_seconds(graph, log, clock):
    from gyro_sim.flow_control.gate import WAIT_REPORT_S

    ledger, gate = make_gate(graph, log, clock, wait_for_ackers=1)
    graph.pubs[ACK_TOPIC] = [MONITOR]
    for _ in range(3):
        clock.advance(WAIT_REPORT_S / 2)
        assert not gate.check(TOPICS)
    said = log.having("still no first sample")
    assert said == [f"info: still no first sample after 5 s, waiting for {MONITOR}: has not said ready yet "
                    "(its subscriptions have not matched a publisher, or a monitor's outputs not yet their readers)"]
    clock.advance(WAIT_REPORT_S)
    assert not gate.check(TOPICS) and len(log.having("still no first sample")) == 2


def test_an_old_format_acknowledger_is_named_as_such(graph, log, clock):
    from gyro_sim.flow_control.gate import WAIT_REPORT_S

    ledger, gate = make_gate(graph, log, clock, wait_for_ackers=1)
    graph.pubs[ACK_TOPIC] = ["/probe"]
    ledger.on_ack("/probe", stamp(3))  # a bare name: no count, never "ready"
    clock.advance(WAIT_REPORT_S)
    gate.check(TOPICS)
    clock.advance(WAIT_REPORT_S)
    assert not gate.check(TOPICS)
    (said,) = log.having("old format")[:1]
    assert "/probe: acknowledges in the old format ('/probe' with no count), so it never says ready" in said


def test_an_acknowledgers_outputs_wait_for_discovery_and_every_listed_reader(graph, clock):
    from gyro_sim.flow_control.gate import OutputsMatched

    cone = "/gyro/cone_angle"
    outputs = OutputsMatched(graph, [cone], clock.s, t0_s=clock.s(), settle_s=3.5, timeout_s=10.0)
    assert not outputs.ready()  # nobody listed yet, but discovery has not had its time
    clock.advance(3.5)
    graph.subs[cone] = [RECORDER]
    assert not outputs.ready()  # the recorder's reader is listed and not matched
    graph.match[cone] = 1
    assert outputs.ready()
    graph.subs[cone] = [RECORDER, "/late"]
    assert outputs.ready()  # once ready it stays so: a later reader is a late joiner
    never = OutputsMatched(graph, ["/x"], clock.s, t0_s=clock.s(), settle_s=3.5, timeout_s=10.0)
    graph.subs["/x"] = ["/incompatible"]
    clock.advance(9.9)
    assert not never.ready()
    clock.advance(0.1)
    assert never.ready()  # a reader that never matches does not hold the run

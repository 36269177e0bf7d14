"""The start gate: what must be on the graph, ready and matched before the first sample.

Discovery takes hundreds of milliseconds: a monitor started before the simulator is not
on its graph in its first milliseconds, and a run that starts at once can be over before
anyone is matched.  So the first sample waits ``discovery_wait_s`` from the start
(less once ``wait_for_ackers`` > 0 acknowledgers are found: an exact count needs no
guess), then until every acknowledging subscriber found by then has said "ready" and is
matched on the acknowledged topic and on each per-sample topic it subscribes to (they are
waited for from the first sample on, :meth:`.ledger.AckLedger.begin`).  Plain subscribers
found by then must be matched too, for at most ``grace_s`` more: one whose QoS is
incompatible never will be.

While it waits, every :data:`WAIT_REPORT_S` it says whom for: each acknowledger not
ready, and one that acknowledges in the old format (no count, so never "ready") as such.

A writer made during the run (gyro/gimbal_truth once a sensor term is on) holds the
samples until it has matched the readers the graph lists for it (:class:`MatchWait`).
An acknowledger's own output writers (the monitor's gyro/cone_angle, ...) are matched to
every reader the graph lists for them before it says "ready" (:class:`OutputsMatched`), so
that a recorder started first records them whole, as it records the simulator's.
"""

from __future__ import annotations

from typing import Callable, Dict, Optional, Sequence

from .adapter import Graph, Log
from .ledger import AckLedger

__all__ = ["StartGate", "MatchWait", "OutputsMatched", "MATCH_GRACE_S", "TRUTH_MATCH_TIMEOUT_S", "WAIT_REPORT_S",
           "OUTPUT_SETTLE_S", "OUTPUT_MATCH_TIMEOUT_S"]

#: After ``discovery_wait_s``, how much longer the first sample waits for discovered
#: plain subscribers to be matched, s (acknowledging ones are waited for however long).
MATCH_GRACE_S = 1.0
#: How long the samples wait, at most, for a new /gyro/gimbal_truth publisher to match the
#: subscriptions the graph lists for it (one that never matches, e.g. transient local, does not hold the run), s.
TRUTH_MATCH_TIMEOUT_S = 2.0
#: While the first sample waits for acknowledgers, how often it says whom for, s.
WAIT_REPORT_S = 5.0
#: How long after its start an acknowledger's output writers are first judged matched, s: above Fast DDS's
#: ~3 s re-announcement of a participant missed in the first burst (seen here under load: a monitor
#: found 3.1 s after the simulator started, in the issue that asked for this).
OUTPUT_SETTLE_S = 3.5
#: How long an acknowledger's "ready" waits, at most, for its output writers to match the readers the
#: graph lists for them (one that never matches, e.g. an incompatible QoS, must not hold the run), s.
OUTPUT_MATCH_TIMEOUT_S = 10.0


class StartGate:
    """Opens once, before the first sample (see the module), on the clock ``clock_s`` (monotonic s)
    from ``t0_s`` (when discovery began: the simulator node's creation)."""

    def __init__(self, ledger: AckLedger, graph: Graph, log: Log, clock_s: Callable[[], float], t0_s: float,
                 discovery_wait_s: float, wait_for_ackers: int, acked_topic: str, grace_s: float = MATCH_GRACE_S):
        """``acked_topic``: the topic the acknowledgements are about, which every acknowledger reads."""
        if wait_for_ackers < 0:
            raise ValueError(f"wait_for_ackers must be >= 0, not {wait_for_ackers}")
        self._ledger, self._graph, self._log, self._clock_s = ledger, graph, log, clock_s
        self._t0_s = t0_s
        self._wait_s = float(discovery_wait_s)
        self._need = int(wait_for_ackers)
        self._acked_topic = acked_topic
        self._grace_s = grace_s
        self._waiting_logged = False
        self._reported_s = 0.0  # (s since t0) when whom it waits for was last said
        #: the gate has opened (it stays open: a paced run may publish nothing at its first ticks)
        self.open = False

    def check(self, topics: Sequence[str]) -> bool:
        """Whether the first sample may go out on the per-sample ``topics`` (our writers on them) now."""
        if self.open:
            return True
        waited = self._clock_s() - self._t0_s
        need, wait_s = self._need, self._wait_s
        ackers = self._ledger.ackers()
        settled = waited >= wait_s or (need > 0 and len(ackers) >= need)
        plain = waited < wait_s + self._grace_s
        # every acknowledger found has said "ready" (its readers matched) and is among the readers
        if settled and len(ackers) >= need and self._ledger.ready(topics, every_reader=plain):
            matched = self._matched(topics, ackers, plain=plain)
            if matched is not None:
                self._ledger.begin()
                self.open = True
                self._log.info(
                    f"first sample after {waited:.2f} s: {len(ackers)} acknowledging subscriber(s); matched "
                    + ", ".join(f"{topic} {n}" for topic, n in matched.items()))
                return True
        if not self._waiting_logged:
            self._log.info(
                (f"waiting for {need} acknowledging subscriber(s) on {self._ledger.ack_topic}" if need else
                 f"waiting {wait_s:g} s for discovery") + " before the first sample")
            self._waiting_logged = True
        elif waited - self._reported_s >= WAIT_REPORT_S:
            self._reported_s = waited
            self._report(waited, len(ackers), need)
        return False

    def _report(self, waited: float, found: int, need: int) -> None:
        """Whom the first sample still waits for, after ``waited`` s."""
        whom = [f"{name}: {why}" for name, why in self._ledger.not_ready().items()]
        if found < need:
            whom.append(f"{need - found} more acknowledging subscriber(s) on {self._ledger.ack_topic} "
                        f"(wait_for_ackers {need}, {found} found)")
        if not whom:
            whom.append("the subscriptions on the graph to be matched")
        self._log.info(f"still no first sample after {waited:.0f} s, waiting for " + "; ".join(whom))

    def _matched(self, topics: Sequence[str], ackers: frozenset, plain: bool) -> Optional[Dict[str, int]]:
        """The matched subscriptions per topic, or None while a discovered one is not matched
        yet: an acknowledger's (at least one per acknowledger on the acked topic), or, with
        ``plain``, anyone's; with ``plain`` also while a publisher on the ack topic has no node
        name yet (discovery tells endpoints before node names: seen here 1.2 s into a run under
        load, a monitor's ack publisher unnamed at 1.0 s)."""
        if self._graph.matched(self._acked_topic) < len(ackers):
            return None
        if plain and None in self._graph.publishers(self._ledger.ack_topic):
            return None
        counts = {}
        for topic in topics:
            found = self._graph.subscribers(topic)
            want = len(found) if plain else sum(1 for name in found if name in ackers)
            counts[topic] = self._graph.matched(topic)
            if counts[topic] < want:
                return None
        return counts


class OutputsMatched:
    """An acknowledger's side: whether its writers on ``topics`` may be counted on to reach every
    reader: ``settle_s`` after ``t0_s`` (discovery finds the readers already up: a participant
    missed in DDS's first announcements is announced again about 3 s later), they have matched
    every reader the graph lists for them, or ``timeout_s`` has passed (one that never matches,
    an incompatible QoS, must not hold the run).  Clock ``clock_s``.  Once true it stays true: it
    decides the first "ready" only (a reader that comes later is a late joiner, as for the
    simulator's own writers)."""

    def __init__(self, graph: Graph, topics: Sequence[str], clock_s: Callable[[], float], t0_s: float,
                 settle_s: float = OUTPUT_SETTLE_S, timeout_s: float = OUTPUT_MATCH_TIMEOUT_S):
        self._graph, self._topics, self._clock_s = graph, tuple(topics), clock_s
        self._t0_s, self._settle_s, self._timeout_s = t0_s, settle_s, timeout_s
        self._done = False

    def ready(self) -> bool:
        if self._done:
            return True
        waited = self._clock_s() - self._t0_s
        self._done = waited >= self._timeout_s or waited >= self._settle_s and all(
            self._graph.matched(t) >= len(self._graph.subscribers(t)) for t in self._topics)
        return self._done


class MatchWait:
    """A writer made during the run holds the samples until it has matched every subscription
    the graph lists on its topic, or for ``timeout_s`` (clock ``clock_s``, monotonic s).

    Until then no sample goes out: a recorder acknowledges nothing while a topic it records
    has a publisher but no message yet, so samples published before the match would be lost
    to it and, with the window full, leave it nothing to acknowledge.
    """

    def __init__(self, graph: Graph, clock_s: Callable[[], float], timeout_s: float = TRUTH_MATCH_TIMEOUT_S):
        self._graph, self._clock_s, self._timeout_s = graph, clock_s, timeout_s
        self._topic: Optional[str] = None
        self._since: Optional[float] = None

    def start(self, topic: str) -> None:
        """Our writer on ``topic`` is new: wait for it."""
        self._topic, self._since = topic, self._clock_s()

    def done(self) -> bool:
        """No new writer is waited for (any more)."""
        if self._since is None:
            return True
        listed = len(self._graph.subscribers(self._topic))
        if self._graph.matched(self._topic) >= listed or self._clock_s() - self._since >= self._timeout_s:
            self._since = None
            return True
        return False

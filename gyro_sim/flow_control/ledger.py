"""The simulator's side: what it knows of every acknowledger, whom it waits for, who fell short."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Dict, List, Optional, Sequence

from .adapter import Graph, Log
from .protocol import ACK_TOPIC, parse_ack_frame_id

__all__ = ["AckLedger", "AckerState", "REPORT_AFTER_S"]

#: How long an acknowledger may hold the simulator back without a new ack before it is named, s.
REPORT_AFTER_S = 1.0


@dataclass
class AckerState:
    """What the simulator knows of one acknowledger."""

    #: the last stamp it acked (None: nothing of this run)
    acked_ns: Optional[int] = None
    #: samples of this run it says it processed (None: bare-name acks)
    count: Optional[int] = None
    #: it said "ready" (or acked a sample of this run)
    ready: bool = False
    #: the sample index and its count at the ack its span starts after (0, 0: waited for from the
    #: start; a late joiner is judged from its first ack at or after ``mark``, see AckLedger.on_ack)
    first: int = 0
    base: int = 0
    #: a late joiner: the sample published when its first ack came (None: not a late joiner)
    mark: Optional[int] = None
    #: a late joiner: ``first`` and ``base`` are set (it has acked sample ``mark`` or later)
    based: bool = False
    #: clock ns of its last ack that said something new
    progress_ns: int = 0
    #: clock ns since which it holds the simulator back (None: it does not)
    holding_ns: Optional[int] = None
    #: dropped after ack_timeout_s: not waited for until its next ack
    dropped: bool = False
    #: why it was dropped (and when taken back), for the final report
    dropped_why: str = ""


class AckLedger:
    """How far the slowest acknowledging subscriber is, whom the simulator waits for, and who
    fell short: fed the acks (:meth:`on_ack`) and reading the graph's publishers on the ack
    topic, on the clock ``clock_ns`` (monotonic ns)."""

    def __init__(self, graph: Graph, log: Log, clock_ns: Callable[[], int], dt_ns: Optional[float] = None,
                 graph_period_s: float = 0.1, absent_grace_s: float = 1.0, timeout_s: float = 0.0,
                 report_after_s: float = REPORT_AFTER_S, ack_topic: str = ACK_TOPIC):
        """``dt_ns``: the sample period (stamp ``i * dt_ns`` is sample ``i``; needed by :meth:`short`
        and :meth:`hold`'s report, not by :meth:`slowest_ns`); ``timeout_s``: drop an
        acknowledger that holds the run back this long without a new ack (0: never)."""
        self._graph = graph
        self._log = log
        self._clock_ns = clock_ns
        #: where the acknowledgements come
        self.ack_topic = ack_topic
        self._dt_ns = float(dt_ns) if dt_ns else 0.0
        self._state: Dict[str, AckerState] = {}
        self._expected: frozenset = frozenset()
        self._founding: Optional[frozenset] = None
        self._last_seen_ns: Dict[str, int] = {}
        self._graph_period_ns = int(graph_period_s * 1e9)
        self._absent_grace_ns = int(absent_grace_s * 1e9)
        self._graph_checked_ns = -self._graph_period_ns
        self._timeout_ns = int(timeout_s * 1e9)
        self._report_after_ns = int(report_after_s * 1e9)
        #: the acknowledgers whose wait was last reported (so it is said once)
        self._reported: frozenset = frozenset()
        #: the last stamp published, as the simulator last said (slowest_ns, hold)
        self._published_ns = 0

    def index(self, t_ns: int) -> int:
        """The sample index of stamp ``t_ns``."""
        return int(round(t_ns / self._dt_ns)) if self._dt_ns else 0

    def on_ack(self, frame_id: str, t_ns: int) -> None:
        """An acknowledgement came: its ``frame_id`` (:mod:`.protocol`) and stamp."""
        name, count = parse_ack_frame_id(frame_id)
        now = self._clock_ns()
        self._last_seen_ns[name] = now
        st = self._state.setdefault(name, AckerState())
        if t_ns == 0:  # "ready": its readers have matched a (new) publisher
            # Its acks, not this, say how far it is: a recorder says it again mid-run when a topic
            # gains a publisher (/gyro/gimbal_truth); an ack from an earlier run counts as nothing
            # anyway (later than what was published, see slowest_ns).
            st.ready, st.progress_ns = True, now
            return
        if st.acked_ns is None and self._dt_ns and self._founding is not None and name not in self._founding:
            # A late joiner: waited for from this ack on.  Until the simulator heard from it, the
            # run was not held for it and may have overwritten samples in its queue, up to the
            # one published now (the mark); after that, never more than ack_window are queued
            # for it.  So it is judged from its first ack of the mark or later.
            st.mark = self.index(self._published_ns)
        if st.mark is not None and not st.based and self.index(t_ns) >= st.mark:
            st.first, st.base, st.based = self.index(t_ns), count or 0, True
        if st.acked_ns != t_ns or st.count != count:
            st.progress_ns = now
        st.acked_ns, st.count, st.ready = t_ns, count, True
        if st.dropped:
            st.dropped = False
            st.holding_ns = None
            st.dropped_why += f", taken back at sample {self.index(t_ns)}"
            self._log.warning(f"{name} acknowledges again (sample {self.index(t_ns)}): waited for from now on")

    def ackers(self) -> frozenset:
        """Fully qualified names of the nodes that publish on the ack topic (graph cached briefly).

        A node stays expected until it has been missing from the graph (and
        silent) for ``absent_grace_s``: graph queries can miss a participant
        for a moment, and dropping a live acknowledger would let the
        simulator run past it.  A publisher whose node name is not
        discovered yet is not an acknowledger that can be matched yet.
        """
        now = self._clock_ns()
        if now - self._graph_checked_ns >= self._graph_period_ns:
            for name in self._graph.publishers(self.ack_topic):
                if name is not None:
                    self._last_seen_ns[name] = now
            expected = frozenset(n for n, t in self._last_seen_ns.items() if now - t <= self._absent_grace_ns)
            if expected != self._expected:
                self._log.info("acknowledging subscribers: " + (", ".join(sorted(expected)) or "none"))
            self._expected = expected
            self._graph_checked_ns = now
        return self._expected

    def ready(self, topics: Sequence[str], every_reader: bool = True) -> bool:
        """Before the first sample: every acknowledger on the graph has said "ready", our writer on
        each of ``topics`` has matched every reader the graph shows there, and every acknowledger
        is among those readers.  A volatile writer sends nothing to a reader it has not matched
        yet: without this, a run could start while an acknowledger's reader was still unmatched
        (a probe's reader made the matched count look complete) and that acknowledger missed the
        first samples, yet acked the last one.  ``every_reader`` False: only the acknowledgers'
        readiness (the caller's own count of their matched readers decides the rest), for a
        plain reader that never matches (incompatible QoS)."""
        ackers = self.ackers()
        if not all(self._state.get(n, AckerState()).ready for n in ackers):
            return False
        readers: set = set()
        for topic in topics:
            listed = self._graph.subscribers(topic)
            readers |= set(listed)
            if every_reader and self._graph.matched(topic) < len(listed):
                return False
        return ackers <= readers  # each reads at least one of them (a recorder may record only some)

    def not_ready(self) -> Dict[str, str]:
        """Before the first sample: each acknowledger on the graph that has not said "ready", and why
        it is waited for (``not ready yet``, or that it acknowledges in the old format, a bare name
        with no count, and so never says it)."""
        out: Dict[str, str] = {}
        for name in sorted(self.ackers()):
            st = self._state.get(name)
            if st is not None and st.ready and st.count is not None:
                continue
            if st is not None and st.acked_ns is not None and st.count is None:
                out[name] = (f"acknowledges in the old format ('{name}' with no count), so it never says "
                             "ready: restart it with this version, or stop it")
            elif st is None or not st.ready:
                out[name] = ("has not said ready yet (its subscriptions have not matched a publisher, or a "
                             "monitor's outputs not yet their readers)")
        return out

    def begin(self) -> None:
        """The run starts now: the acknowledgers on the graph now are waited for from the first sample.

        One that appears later (a monitor or recorder started late) has missed
        the start anyway; it is waited for from its first acknowledgement on,
        instead of stalling the run for samples it never got.
        """
        self._founding = self.ackers()

    def slowest_ns(self, published_ns: int) -> Optional[int]:
        """The least stamp acked by every acker that is waited for (None when there is none).

        An ack later than what was published comes from an earlier run (a
        restarted simulator) and counts as nothing acked yet; a dropped
        acknowledger (:meth:`hold`) is not waited for.
        """
        least: Optional[int] = None
        for t in self._waited_for(published_ns).values():
            least = t if least is None else min(least, t)
        return least

    def _waited_for(self, published_ns: int) -> Dict[str, int]:
        """Each acknowledger waited for, and the stamp it has acked (0: nothing yet)."""
        self._published_ns = published_ns
        ackers = self.ackers()
        # before begin(), every acknowledger on the graph is waited for
        founding = ackers if self._founding is None else self._founding
        out: Dict[str, int] = {}
        for name in ackers:
            st = self._state.get(name)
            if st is not None and st.dropped:
                continue
            t = None if st is None else st.acked_ns
            if t is None or t > published_ns:
                if name not in founding:
                    continue  # a late joiner: not waited for before it acknowledges
                t = 0
            out[name] = t
        return out

    def hold(self, need_ns: int, published_ns: int) -> None:
        """The simulator cannot go on until every acknowledger has acked ``need_ns``.

        Those that have not are holding it back: after ``report_after_s`` without
        a new ack they are named, once per wait; after ``timeout_s`` (if not 0)
        each is dropped, with a warning, until it acknowledges again.  Called at
        every step; cheap when nobody holds the run back.
        """
        now = self._clock_ns()
        holding = []
        for name, t in self._waited_for(published_ns).items():
            st = self._state.setdefault(name, AckerState())
            if t >= need_ns:
                st.holding_ns = None
                continue
            if st.holding_ns is None:
                st.holding_ns = now
            if now - max(st.holding_ns, st.progress_ns) >= self._report_after_ns:
                holding.append(name)
            if self._timeout_ns and now - max(st.holding_ns, st.progress_ns) >= self._timeout_ns:
                st.dropped = True
                st.dropped_why = (f"no acknowledgement for {self._timeout_ns / 1e9:g} s "
                                  f"at sample {self.index(published_ns)}")
                self._log.warning(
                    f"dropping {name}: {st.dropped_why} (acked sample {self.index(t)}); going on without it")
        # Reset to nobody whenever no one has stalled yet: every new stall starts so (it takes
        # report_after_s), so each is named once, a second freeze again.
        waiting = frozenset(n for n in holding if not self._state[n].dropped)
        if waiting and waiting != self._reported:
            self._log.info(
                f"waiting for acknowledgements at sample {self.index(published_ns)} from: " + ", ".join(
                    f"{n} (acked sample {self.index(self._state[n].acked_ns or 0)})"
                    for n in sorted(waiting)))
        self._reported = waiting

    def short(self, published: int, measured: Optional[Callable[[int], int]] = None) -> Dict[str, Dict[str, Any]]:
        """The acknowledgers that did not process every sample of their span, or were dropped on
        the way, by name: ``short`` (samples, 0 for one dropped that caught up), ``processed``,
        ``expected``, ``acked`` (last sample index) and ``dropped`` (why, if it was).  One with
        bare-name acks (no count) is judged by its last acked stamp only.  ``measured(i)``: how
        many of samples 1..i were published on /gyro/gimbal (the sensor model drops some; the
        counts are of those), all of them by default."""
        measured = measured or (lambda i: i)
        out: Dict[str, Dict[str, Any]] = {}
        founding = self._founding or frozenset()
        for name, st in sorted(self._state.items()):
            if name not in founding and st.acked_ns is None:
                continue  # never part of this run
            acked = self.index(st.acked_ns) if st.acked_ns is not None else 0
            if st.mark is not None and not st.based:  # a late joiner that never acked its mark
                first, by_count = st.mark, False
            else:
                first, by_count = st.first, st.count is not None
            expected = measured(published) - measured(first)
            processed = (st.count - st.base) if by_count else max(0, measured(acked) - measured(first))
            if processed < expected or st.dropped_why:
                out[name] = {"short": max(0, expected - processed), "processed": processed, "expected": expected,
                             "acked": acked, "dropped": st.dropped_why or None}
        return out

    def dropped(self) -> List[str]:
        """Acknowledgers dropped now (not waited for until they ack again)."""
        return sorted(n for n, st in self._state.items() if st.dropped)

    def forget(self) -> None:
        """Forget every acknowledger's state (a replay starting over)."""
        self._state.clear()

"""The fitted cycle's refits on another core, so that a live run never waits for them (pure).

A refit of the full model costs tenths of a second of CPU
(:mod:`gyro_monitor.cycle_fit`); ``gyro_stack`` at full speed completes
a revolution in well under that.  :class:`BackgroundFitter` keeps the
:class:`~gyro_monitor.cycle_fit.CycleFitter` in a worker process: the
monitor ships each revolution's samples with a refit request and goes on;
the worker answers with the newest :class:`~gyro_monitor.cycle_fit.FittedCycle`,
its residuals' noise terms already worked out (``FittedCycle.residual_noise``).
When requests come faster than refits, the worker fits the newest data and
skips the requests it has fallen behind on (the samples are all kept), so it
refits every revolution whenever the run is paced slower than a refit (any
real-time run) and as often as it can otherwise.  :meth:`BackgroundFitter.final`
gives a fit of every sample, so a run's last answer covers all of it: the
worker's, when its newest answer already covers every sample, otherwise one
fitted in the caller's process.  Samples and requests go to the worker from a
thread of their own, so a worker that does not keep up never holds up the run
(a send blocks once the pipe is full).  The worker runs niced below the run, so on a
loaded machine it may be far behind when the run ends; waited for, it kept a
Ctrl-C'd ``gyro_stack`` beside two CPU hogs up to 69 s in its last fit
(measured), while the run it was niced for was already over.

That makes a run at full speed depend on the machine's load: which fit a revolution is
judged on, and so when a verdict settles.  ``lag=k`` makes it deterministic instead
(``gyro_stack``, whose run ends when its verdict settles): every ``k``-th request is
fitted, in order, and :meth:`BackgroundFitter.latest` gives the newest of those fits asked
for at least ``k`` requests ago, waiting for it if it has not come, so the run goes on for
``k`` revolutions beside each refit; the worker runs at the caller's priority (the run may
wait for it) and :meth:`~BackgroundFitter.final` waits for its fit of every sample.

:class:`InlineFitter` has the same interface and fits in the caller's
thread, every time it is asked: ``gyro_monitor --bag`` uses it, and its
answers are the same whatever the machine's speed.

The worker is a ``spawn``-ed process (no fork of a process with DDS threads)
that exits when its pipe closes, so it never outlives the monitor, even one
killed with SIGKILL.  It starts at the first refit request (in lockstep, at
once): a monitor that never sees a full revolution never starts one.
"""

from __future__ import annotations

import multiprocessing
import os
import queue
import threading
from typing import Any, Dict, List, Mapping, Optional, Tuple

__all__ = ["InlineFitter", "BackgroundFitter", "make_fitter"]

Sample = Tuple[float, float, float]
#: the worker's niceness: below the run it watches
WORKER_NICE = 10
#: how long :meth:`BackgroundFitter.close` gives the worker to take "stop" before it is killed, s
STOP_WAIT_S = 0.5
_THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


class InlineFitter:
    """Refits in the caller's thread: deterministic, for offline analysis."""

    def __init__(self, values: Mapping[str, Any], options: Optional[Mapping[str, Any]] = None):
        from .cycle_fit import CycleFitter

        self._fitter = CycleFitter(values, options)
        self._latest: Any = None
        #: samples added, and how many had been at the last refit (the fitter's own count stops
        #: growing once its window is full, and a fit skips the samples near gimbal lock)
        self._added = 0
        self._fitted_at = -1

    def add(self, tau: float, alpha1: float, alpha2: float) -> None:
        self._fitter.add(tau, alpha1, alpha2)
        self._added += 1

    def request(self) -> None:
        self._latest = self._fitter.refit()
        self._fitted_at = self._added

    def latest(self) -> Any:
        return self._latest

    def final(self) -> Any:
        """The fit of every sample added: the last refit's if none came since, else a new one."""
        if self._latest is None or self._fitted_at != self._added:
            self.request()
        return self._latest

    def reset(self, values: Optional[Mapping[str, Any]] = None) -> None:
        if values is not None:
            self._fitter.set_nominal(values)
        self._fitter.reset()
        self._latest = None
        self._fitted_at = -1

    def close(self) -> None:
        pass


def _worker(conn: Any, values: Mapping[str, Any], options: Optional[Mapping[str, Any]],
            lockstep: bool = False) -> None:
    """The worker process: samples and requests in, fits out, until the pipe closes.

    It runs at a lower priority (nice 10): the run it watches comes first, the refits take
    what CPU is left (on a machine with a core to spare, all of one).  ``lockstep``: every
    request is fitted, in order, at the caller's priority (the caller waits for each)."""
    if not lockstep:
        try:
            os.nice(WORKER_NICE)
        except OSError:
            pass
    from .cycle_fit import CycleFitter

    fitter = CycleFitter(values, options)
    while True:
        try:
            msg = conn.recv()
        except (EOFError, OSError):
            return
        # take everything already waiting: samples are all kept, only the newest request is fitted
        batch = [msg]
        while not lockstep and conn.poll():
            try:
                batch.append(conn.recv())
            except (EOFError, OSError):
                return
        want: Optional[int] = None  # the newest refit request's ticket
        for kind, payload, ticket in batch:
            if kind == "samples":
                for s in payload:
                    fitter.add(*s)
            elif kind == "reset":
                if payload is not None:
                    fitter.set_nominal(payload)
                fitter.reset()
                want = None
            elif kind == "refit":
                want = ticket
            elif kind == "stop":
                return
        if want is not None:
            try:
                result = fitter.refit()
                # the residuals' noise terms too, here: the monitor reports them with every fit it
                # takes (/diagnostics once a revolution), and they cost a fifth of a refit; worked
                # out in the monitor's process, they held gyro_stack's run for 44 of its 150 s
                # (moscow_realistic_noisy, cProfile).  Computed, the value is pickled with the fit.
                getattr(result, "residual_noise", None)
            except Exception as exc:  # noqa: BLE001 - a fitter bug must not leave the monitor waiting
                result = ("error", f"{type(exc).__name__}: {exc}")
            try:
                conn.send((want, result))
            except (BrokenPipeError, OSError):
                return


class BackgroundFitter:
    """The same interface as :class:`InlineFitter`, fitting in a worker process."""

    def __init__(self, values: Mapping[str, Any], options: Optional[Mapping[str, Any]] = None,
                 lag: Optional[int] = None):
        """``lag``: None, the newest fit the worker has answered with; ``k``: every k-th
        request fitted, each used from k requests later on, waited for (see the module)."""
        if lag is not None and lag < 1:
            raise ValueError(f"lag must be None or at least 1, not {lag}")
        self._lag = lag
        #: what the worker starts with (a reset before it starts changes them)
        self._values, self._options = dict(values), dict(options or {})
        #: the worker, its pipe and the sender thread: None until the worker is needed (:meth:`start`)
        self._proc: Any = None
        self._conn: Any = None
        self._sender: Optional[threading.Thread] = None
        self._outbox: "queue.SimpleQueue[Any]" = queue.SimpleQueue()
        from .cycle_fit import CycleFitter

        #: the same samples in this process, for a last fit the worker has not caught up with (final);
        #: in lockstep the worker's is waited for instead
        self._mirror = CycleFitter(values, options) if lag is None else None
        #: lockstep: requests since the last reset; (request number, ticket) of those sent and not
        #: yet behind the one in use; answers not used yet
        self._requests = 0
        self._refits: List[Tuple[int, int]] = []
        self._answers: Dict[int, Any] = {}
        self._latest_ticket = 0
        self._pending: List[Sample] = []
        self._ticket = 0
        #: samples added in all, and how many each request's fit covers (by ticket)
        self._added = 0
        self._covers: Dict[int, int] = {}
        self._latest_covers = -1
        #: answers to tickets up to this one were asked before the last reset, and are dropped
        self._reset_ticket = 0
        self._latest: Any = None
        self.error: Optional[str] = None
        if lag is not None:
            self.start()  # lockstep (gyro_stack) fits from its first revolutions on: start it beside them

    def start(self) -> None:
        """Start the worker process, if it has not started: the first refit request does, in lockstep
        the constructor.  A live monitor whose run ends, or whose configuration changes, before
        its first full revolution never starts one (a spawned process importing the fit: 1.4 to
        1.7 CPU-s here)."""
        if self._proc is not None:
            return
        ctx = multiprocessing.get_context("spawn")
        self._conn, child = ctx.Pipe()
        self._proc = ctx.Process(target=_worker, args=(child, self._values, self._options, self._lag is not None),
                                 name="gyro_monitor fit", daemon=True)
        # one thread of BLAS in the worker: it is one background job, not a second parallel program
        saved = {k: os.environ.get(k) for k in _THREAD_VARS}
        os.environ.update({k: "1" for k in _THREAD_VARS})
        try:
            self._proc.start()
        finally:
            for k, v in saved.items():
                if v is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = v
        child.close()
        # What goes to the worker is sent by a thread of its own: a send blocks once the pipe is full,
        # and a worker starved of CPU (niced, beside busier processes) empties it only as fast as it
        # runs.  Sent from the caller's thread, gyro_stack beside two CPU hogs ran at the worker's pace,
        # blocked in the socket's send (221 s instead of 40 s for moscow_realistic).
        self._sender = threading.Thread(target=self._send_loop, name="gyro_monitor fit sender", daemon=True)
        self._sender.start()

    def add(self, tau: float, alpha1: float, alpha2: float) -> None:
        self._pending.append((tau, alpha1, alpha2))
        if self._mirror is not None:
            self._mirror.add(tau, alpha1, alpha2)
        self._added += 1

    def _send_loop(self) -> None:
        """The sender thread: the outbox's messages to the worker in order, until None or a broken pipe."""
        while True:
            item = self._outbox.get()
            if item is None:
                return
            try:
                self._conn.send(item)
            except (BrokenPipeError, OSError) as exc:
                self.error = f"the fit worker is gone: {exc}"
                return

    def _send(self, kind: str, payload: Any = None) -> int:
        """Queue the samples not yet shipped, then the message; returns at once (the sender thread sends).
        A refit starts the worker if it has not started (:meth:`start`)."""
        if kind == "refit":
            self.start()
        if self._pending:
            self._outbox.put(("samples", self._pending, 0))
            self._pending = []
        self._ticket += 1
        self._covers[self._ticket] = self._added
        self._outbox.put((kind, payload, self._ticket))
        return self._ticket

    def request(self) -> None:
        """Ship the samples so far and ask for a refit; returns at once."""
        self._requests += 1
        if self._lag is None:
            self._send("refit")
            self._collect()
        elif self._requests % self._lag == 0:  # lockstep: one of the requests fitted
            self._refits.append((self._requests, self._send("refit")))

    def _wait_for(self, ticket: int) -> bool:
        """Lockstep: take the worker's answers until the one to ``ticket`` has come (False: the
        worker is gone)."""
        while ticket not in self._answers:
            try:
                if not self._conn.poll(1.0):
                    if not self._proc.is_alive():
                        self.error = f"the fit worker is gone (exit code {self._proc.exitcode})"
                        return False
                    continue
                answered, result = self._conn.recv()
            except (EOFError, OSError) as exc:
                self.error = f"the fit worker is gone: {exc}"
                return False
            if answered > self._reset_ticket:
                self._answers[answered] = result
        return True

    def _use(self, ticket: int) -> Any:
        """Lockstep: the fit answered to ``ticket`` becomes the latest (older answers and their
        bookkeeping go)."""
        if ticket != self._latest_ticket and self._wait_for(ticket):
            self._accept(self._answers.pop(ticket), self._covers.pop(ticket, -1))
            for old in [t for t in self._answers if t < ticket]:
                del self._answers[old]
            for old in [t for t in self._covers if t < ticket]:
                del self._covers[old]
            self._refits = [r for r in self._refits if r[1] >= ticket]
            self._latest_ticket = ticket
        return self._latest

    def _accept(self, result: Any, covers: int) -> None:
        """A worker's answer: the latest fit (covering ``covers`` samples), or its error."""
        if isinstance(result, tuple) and result and result[0] == "error":
            self.error = result[1]
        else:
            self._latest, self._latest_covers = result, covers

    def _collect(self) -> None:
        """Take every answer already waiting (never blocks)."""
        if self._proc is None:
            return  # no worker yet: nothing asked
        try:
            while self._conn.poll(0.0):
                ticket, result = self._conn.recv()
                covers = self._covers.pop(ticket, -1)
                if ticket <= self._reset_ticket:
                    continue  # a fit of the samples before the reset
                self._accept(result, covers)
        except (EOFError, OSError) as exc:
            self.error = f"the fit worker is gone: {exc}"

    def latest(self) -> Any:
        """The newest fit the worker has answered with (None before the first); in lockstep
        (``lag`` k) the fit of the request k requests back, waited for."""
        if self._lag is not None:
            due = [ticket for n, ticket in self._refits if n <= self._requests - self._lag]
            return self._use(due[-1]) if due else self._latest
        self._collect()
        return self._latest

    def final(self) -> Any:
        """A fit of every sample so far: the worker's newest answer if it covers them all, else one
        fitted here, at the caller's priority (a cold start, as the worker's first fit), and the
        worker stops (the end of the data: nothing is asked of it after this).  In lockstep the
        worker's fit of every sample, waited for (asked for if the last request left some out)."""
        if self._lag is not None:
            newest = self._refits[-1][1] if self._refits else self._latest_ticket
            covered = self._latest_covers if newest == self._latest_ticket else self._covers.get(newest, -1)
            if not newest or covered != self._added:
                newest = self._send("refit")
                self._refits.append((self._requests, newest))
            return self._use(newest)
        self._collect()
        if self._latest is not None and self._latest_covers == self._added:
            return self._latest
        self._stop_worker()
        self._latest, self._latest_covers = self._mirror.refit(), self._added
        return self._latest

    def reset(self, values: Optional[Mapping[str, Any]] = None) -> None:
        self._pending = []
        self._latest, self._latest_covers = None, -1
        self._requests, self._refits, self._answers, self._latest_ticket = 0, [], {}, 0
        if self._mirror is not None:
            if values is not None:
                self._mirror.set_nominal(values)
            self._mirror.reset()
        if self._proc is None:  # the worker will start with these values and no samples
            if values is not None:
                self._values = dict(values)
            self._reset_ticket = self._ticket
            return
        self._reset_ticket = self._send("reset", None if values is None else dict(values))

    def _stop_worker(self) -> None:
        if self._proc is not None:
            self._outbox.put(("stop", None, 0))

    def close(self) -> None:
        if self._proc is None:
            return  # never started: nothing to stop
        self._stop_worker()
        self._outbox.put(None)  # the sender's last message
        # an idle worker takes "stop" at once; a busy one would finish its refit first, niced, on a
        # loaded machine for seconds, and nothing waits for that refit any more: it is killed (which
        # also ends a send the sender thread is blocked in)
        self._proc.join(timeout=STOP_WAIT_S)
        if self._proc.is_alive():
            self._proc.kill()
            self._proc.join()
        self._sender.join(timeout=STOP_WAIT_S)
        self._conn.close()


def make_fitter(mode: str, values: Mapping[str, Any], options: Optional[Mapping[str, Any]] = None,
                background_ok: bool = True, lag: Optional[int] = None) -> Any:
    """``mode``: ``inline``, ``background``, or ``auto`` (background where the caller allows it);
    ``lag``: a background fitter's lockstep lag (:class:`BackgroundFitter`)."""
    if mode == "background" or (mode == "auto" and background_ok):
        return BackgroundFitter(values, options, lag=lag)
    return InlineFitter(values, options)


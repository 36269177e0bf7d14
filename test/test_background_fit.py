"""The fitted cycle's worker process (gyro_monitor.background): its last answer covers every sample.

The worker runs niced below the run it watches.  Beside CPU hogs it falls far behind, and
``gyro_stack`` once waited more than a minute for its last fit after a Ctrl-C (a CI failure:
"stack still running after 30 s").  Stopping the worker (SIGSTOP) is that starvation made
exact: :meth:`BackgroundFitter.final` must still answer at once, with a fit of every sample.
"""

from __future__ import annotations

import os
import signal

import pytest
from estimator_support import samples
from support import scenario, wait_until

from gyro_monitor.background import BackgroundFitter
from gyro_monitor.cycle_fit import CycleFitter

pytestmark = pytest.mark.ros  # a worker process

SPR = 90
OPTIONS = {"window_revolutions": 10.0}


def _data():
    values = scenario("moscow_stable", samples_per_revolution=SPR, noise_sigma_rad=[0.0, 0.0])
    taus = [(t_ns * 1e-9 * values["earth_rate"], a1, a2) for t_ns, (a1, a2) in samples(values, 4)]
    return values, taus


def _cold(values, taus):
    """The fit of every sample by a fitter that has not fitted before (the worker's first fit)."""
    ref = CycleFitter(values, OPTIONS)
    for s in taus:
        ref.add(*s)
    return ref.refit()


def test_a_starved_worker_does_not_hold_the_last_fit():
    values, taus = _data()
    fitter = BackgroundFitter(values, OPTIONS)
    try:
        for i, s in enumerate(taus[:3 * SPR], 1):
            fitter.add(*s)
            if i % SPR == 0:
                fitter.request()
        wait_until(None, lambda: fitter.latest() is not None, 60, "the worker's first answer")
        os.kill(fitter._proc.pid, signal.SIGSTOP)  # starved: it answers nothing more
        for s in taus[3 * SPR:]:
            fitter.add(*s)
        fitter.request()
        last = fitter.final()
        assert last.samples_used == len(taus), last.message
        assert last.to_json() == _cold(values, taus).to_json()  # the same fit, made in this process
    finally:
        os.kill(fitter._proc.pid, signal.SIGCONT)
        fitter.close()
    assert not fitter._proc.is_alive()


@pytest.fixture
def fed():
    """A worker given every sample and asked for a refit (closed after the test)."""
    values, taus = _data()
    fitter = BackgroundFitter(values, OPTIONS)
    for s in taus:
        fitter.add(*s)
    fitter.request()
    yield values, taus, fitter
    fitter.close()


def test_a_worker_that_has_caught_up_gives_the_last_fit(fed):
    values, taus, fitter = fed
    wait_until(None, lambda: fitter.latest() is not None, 60, "the worker's answer")
    answered = fitter.latest()
    assert answered.samples_used == len(taus)
    assert fitter.final() is answered  # nothing fitted again here
    # its noise terms came with it, worked out in the worker: reading them costs this process nothing
    assert "residual_noise" in vars(answered)
    assert answered.residual_noise.to_json() == _cold(values, taus).residual_noise.to_json()


def test_after_a_reset_the_last_fit_is_of_the_new_samples_only(fed):
    values, taus, fitter = fed
    fitter.reset()
    for s in taus[:3 * SPR]:
        fitter.add(*s)
    last = fitter.final()
    assert last.samples_used == 3 * SPR
    assert last.to_json() == _cold(values, taus[:3 * SPR]).to_json()


def test_no_worker_starts_before_the_first_refit_request():
    """A live monitor whose run ends before its first full revolution starts no worker: its last
    fit is made in this process."""
    values, taus = _data()
    fitter = BackgroundFitter(values, OPTIONS)
    try:
        for s in taus[:2 * SPR]:
            fitter.add(*s)
        fitter.reset()  # a configuration change, say: still nothing to start
        for s in taus[:3 * SPR]:
            fitter.add(*s)
        assert fitter._proc is None and fitter.latest() is None
        last = fitter.final()
        assert fitter._proc is None
        assert last.to_json() == _cold(values, taus[:3 * SPR]).to_json()
    finally:
        fitter.close()


def test_a_worker_started_after_a_reset_fits_with_the_new_nominal_values():
    values, taus = _data()
    other = dict(values, m21=values["m21"] * 1.3)
    fitter = BackgroundFitter(values, OPTIONS)
    try:
        fitter.reset(other)  # before the worker started: it must start with the new values
        for s in taus:
            fitter.add(*s)
        fitter.request()
        assert fitter._proc is not None
        wait_until(None, lambda: fitter.latest() is not None, 60, "the worker's answer")
        answered = fitter.latest().to_json()
        assert answered == _cold(other, taus).to_json()
        assert answered != _cold(values, taus).to_json()  # the nominal values tell the two fits apart
    finally:
        fitter.close()
    assert not fitter._proc.is_alive()


def test_a_stopped_worker_never_holds_up_the_run():
    """A worker that takes nothing (SIGSTOP: a niced worker beside busier processes, made exact):
    the samples and requests of 200 revolutions, far more than a pipe holds, go in without waiting
    for it.  Sent from the caller's thread, the first full pipe blocked add/request for ever (as
    gyro_stack beside two CPU hogs ran at the starved worker's pace)."""
    import threading

    values, taus = _data()
    fitter = BackgroundFitter(values, OPTIONS)
    fitter.start()
    os.kill(fitter._proc.pid, signal.SIGSTOP)
    fed = threading.Event()

    def feed():
        for rev in range(200):
            for tau, a1, a2 in taus[:SPR]:
                fitter.add(tau + rev * 2 * 3.141592653589793, a1, a2)
            fitter.request()
        fed.set()

    threading.Thread(target=feed, daemon=True).start()
    try:
        assert fed.wait(60), "add/request waited for a worker that takes nothing"
        assert fitter.latest() is None  # it answered nothing, and nothing waited for it
    finally:
        os.kill(fitter._proc.pid, signal.SIGCONT)
        fitter.close()
    assert not fitter._proc.is_alive()


@pytest.mark.parametrize("lag", [1, 3])
def test_in_lockstep_the_fits_are_those_made_in_line_whatever_the_workers_speed(lag):
    """``lag=k`` (gyro_stack): every k-th request is fitted and used from k requests later on,
    waited for, so each revolution is judged on the same fit however fast the worker is.  Here
    the worker is stopped (SIGSTOP) over three requests: every answer must still be the fit an
    in-line fitter makes at the same request (the same samples; the same torques to rounding:
    the worker's BLAS may sum in another order), and the last one its fit of every sample.
    (With the newest answer instead, which fit a revolution saw, and so when gyro_stack's
    verdict settled, depended on the load: moscow_realistic_noisy ended INCONCLUSIVE once.)"""
    values, taus = _data()  # four revolutions: the window of ten never fills, each fit has more samples
    fitter = BackgroundFitter(values, OPTIONS, lag=lag)
    ref = CycleFitter(values, OPTIONS)
    made = {}  # request number -> the in-line fit made at it
    seen = []  # (request, the in-line fit latest() should give, what it gave)
    requests = 0
    try:
        for i, s in enumerate(taus, 1):
            fitter.add(*s)
            ref.add(*s)
            if i % (SPR // 3) == 0:  # 12 requests
                requests += 1
                if requests == 4:
                    os.kill(fitter._proc.pid, signal.SIGSTOP)
                fitter.request()
                if requests % lag == 0:
                    made[requests] = ref.refit()
                if requests == 6:
                    os.kill(fitter._proc.pid, signal.SIGCONT)
                if requests in (4, 5):
                    continue  # latest() would wait for the stopped worker
                due = max((n for n in made if n <= requests - lag), default=None)
                seen.append((requests, None if due is None else made[due], fitter.latest()))
        last = fitter.final()
        full = ref.refit()
    finally:
        os.kill(fitter._proc.pid, signal.SIGCONT)
        fitter.close()
    assert sum(want is not None for _, want, _ in seen) >= 12 // lag - 3
    for request, want, got in seen:
        if want is None:
            assert got is None, request
            continue
        assert got.samples_used == want.samples_used, (request, got.samples_used, want.samples_used)
        assert got.torques == pytest.approx(want.torques, rel=1e-6, abs=1e-12), request
    assert last.samples_used == full.samples_used == len(taus), last.message
    assert last.torques == pytest.approx(full.torques, rel=1e-6, abs=1e-12)

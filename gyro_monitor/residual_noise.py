"""A fit's residuals as an Allan deviation, and the IEEE noise terms read off it (numpy, scipy, allantools).

What a gyro test engineer looks at (IEEE Std 952-1997 and 1431-2004, the
Allan variance method): for each angle, the overlapping Allan deviation of
the residual series ``r`` (rad) at octave-spaced averaging times
``tau = m tau0``, with its 95% interval, and three noise terms fitted to it.

**Which deviation.**  The residual is the quantity whose noise is analysed,
the analogue of a gyro's rate output in IEEE Std 952: its Allan deviation is
the two-sample deviation of its averages over ``tau``,
``sigma^2(tau) = 1/2 <(rbar_{k+1} - rbar_k)^2>``, in rad.  That is what
allantools computes for ``data_type="freq"`` (its name for the averaged
quantity; ``"phase"`` would take ``r`` as the *integral* of that quantity and
give rad/s, for which the terms below have no meaning).  The rate is the
samples' ``1 / tau0``.  docs/noise.md derives the slopes.

**The terms**, each a variance that adds (``m = tau / tau0``)::

    sigma^2(tau) = W^2 / m                       white angle noise W (rad): W is the noise's sd
                 + N^2 tau0 (2 m^2 + 1) / (6 m)  random-walk bias N (rad/sqrt(s)): N^2 tau / 3 for m >> 1
                 + (0.664 B)^2                   bias instability B (rad): IEEE's flat floor / 0.664

The white term is exact for the overlapping estimator's expectation; the
walk's is the exact expectation for a walk sampled every ``tau0``
(b_{k+1} = b_k + N sqrt(tau0) w, as gyro_sim's sensor draws it); the floor is
IEEE Std 952's flicker (1/f) term, sqrt(2 ln 2 / pi) = 0.664.  A Gauss-Markov
bias of sd s gives a bump, not a floor: its B is not s.  Quantisation by a
step q is white too and adds ``q^2 / 12`` to ``W^2``; it cannot be told apart,
so ``q / sqrt(12)`` is reported beside W, not fitted.

**The fit** is the maximum likelihood of the three variances (each >= 0)
with each ``sigma^2(tau)`` estimate distributed as its expectation times
``chi^2_nu / nu``, ``nu`` the equivalent degrees of freedom of Greenhall
(allantools.edf_greenhall) for the noise type that dominates the fitted
model at that tau, iterated (the taus are taken as independent).  Each
term's 95% interval is its profile-likelihood interval (likelihood ratio
3.84, chi^2 with one degree of freedom); a term whose interval reaches 0 is
*null*: reported as ``None`` with its interval ``[0, upper]``, and leaves
the model (the least significant first) before the others are fitted
again.  Each
deviation's own 95% interval is the chi^2 interval of allantools'
``confidence_interval`` with the same ``nu``.

**Sampling.**  The interval ``tau0`` is the median of the time steps, and the
times are placed on the grid ``t_first + k tau0``.  Within 0.1% of it and
without a missing ``k``: ``"even"``.  A gap of more than ``FILL_MAX_SAMPLES``
missing samples splits the series into stretches, each analysed alone: the
squared differences and the degrees of freedom are summed over the
stretches, and no difference spans such a gap (``"stretches"`` when that is
all).  ``"resampled"``: the times are off the grid (jittered: each grid point
takes the nearest sample, the others are dropped), or short gaps (up to
``FILL_MAX_SAMPLES`` missing samples, as scattered dropouts leave) are filled
linearly from their neighbours, so that dropouts do not cut the long taus
away; a filled point, linear in its neighbours, carries less white noise than
a sample, which lowers the white level a little.

Pure: no rclpy.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from typing import Any, Dict, List, Optional, Sequence, Tuple

import numpy as np

from .noise_likelihood import NoiseLikelihood, profile_interval

__all__ = ["FILL_MAX_SAMPLES", "FLICKER_FLOOR", "LEVEL", "AllanDeviation", "AllanVariances", "Stretch",
           "NoiseTerm", "NoiseTerms", "ResidualNoise", "allan_deviation", "allan_variances", "fit_noise_terms",
           "residual_noise", "sampled_stretches", "noise_key_values", "noise_terms_text", "terms_basis"]


def _allantools() -> Any:
    """allantools, imported when first used: with scipy.stats it is half a second of every monitor
    process's start, and most of those never fit a cycle (a --help, a refused bag, a short run)."""
    import allantools

    return allantools


#: IEEE Std 952-1997: a flicker (bias instability) coefficient B gives the flat Allan deviation 0.664 B
FLICKER_FLOOR = 0.664
#: the level of every interval here (the deviations' chi^2 intervals; the terms' profile intervals,
#: noise_likelihood.LR95)
LEVEL = 0.95
#: times within this fraction of tau0 of the grid are on it
_GRID_TOLERANCE = 1e-3
#: gaps of up to this many missing samples are filled (linear in the neighbours); longer ones split the series
FILL_MAX_SAMPLES = 3
#: noise types of the terms in allantools' alpha (S_y(f) ~ f^alpha): white 0, random walk -2, flicker -1
_ALPHAS = (0, -2, -1)
_NAMES = ("white", "bias_random_walk", "bias_instability")


@dataclass(frozen=True)
class AllanDeviation:
    """One angle's overlapping Allan deviation (rad) at ``tau_s`` with its 95% interval."""

    tau_s: Tuple[float, ...]
    adev_rad: Tuple[float, ...]
    ci95_low_rad: Tuple[float, ...]
    ci95_high_rad: Tuple[float, ...]
    #: the equivalent degrees of freedom of each point (Greenhall)
    edf: Tuple[float, ...]

    def to_json(self) -> Dict[str, Any]:
        return {"tau_s": list(self.tau_s), "adev_rad": list(self.adev_rad),
                "ci95_low_rad": list(self.ci95_low_rad), "ci95_high_rad": list(self.ci95_high_rad)}


@dataclass(frozen=True)
class NoiseTerm:
    """One fitted term: its value (``None`` if null) and its 95% interval (``None`` if not fitted)."""

    value: Optional[float]
    ci95: Optional[Tuple[float, float]]

    @property
    def null(self) -> bool:
        return self.value is None


@dataclass(frozen=True)
class NoiseTerms:
    """The IEEE noise terms of one angle's residuals."""

    white_rad: NoiseTerm
    bias_random_walk_rad_per_sqrt_s: NoiseTerm
    bias_instability_rad: NoiseTerm
    #: q / sqrt(12) for the known quantisation step q (None if unknown): the white term's part it explains
    quantization_part_rad: Optional[float]

    def to_json(self) -> Dict[str, Any]:
        out: Dict[str, Any] = {}
        for key, term in (("white_rad", self.white_rad),
                          ("bias_random_walk_rad_per_sqrt_s", self.bias_random_walk_rad_per_sqrt_s),
                          ("bias_instability_rad", self.bias_instability_rad)):
            out[key] = term.value
            # an upper bound the data do not limit is inf, which JSON has not: null
            out[key + "_ci95"] = None if term.ci95 is None else [v if math.isfinite(v) else None for v in term.ci95]
            if key == "white_rad":
                out["quantization_part_rad"] = self.quantization_part_rad
        return out


@dataclass(frozen=True)
class ResidualNoise:
    """Every angle's deviation and terms, and how the times were sampled (``even``, ``stretches``,
    ``resampled``)."""

    residual_adev: Tuple[AllanDeviation, ...]
    noise_terms: Tuple[NoiseTerms, ...]
    sampling: str
    #: the sample interval the taus are multiples of, s
    tau0_s: float

    def to_json(self) -> Dict[str, Any]:
        """``residual_adev`` and ``noise_terms``, one object per angle in the order given; ``sampling`` in
        each deviation's object."""
        return {"residual_adev": [dict(a.to_json(), sampling=self.sampling) for a in self.residual_adev],
                "noise_terms": [t.to_json() for t in self.noise_terms]}


# -- sampling ---------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Stretch:
    """A gap-free run of the sample grid: the samples in it (indices into the times) and their grid
    positions ``k`` (``t ~ t_first + k tau0``); grid points between them are filled (module doc)."""

    index: np.ndarray
    k: np.ndarray

    def values(self, r: np.ndarray) -> np.ndarray:
        """``r`` at every grid point of the stretch: the samples' own values, linear in between."""
        grid = np.arange(self.k[0], self.k[-1] + 1)
        if len(grid) == len(self.k):
            return r[self.index]
        return np.interp(grid, self.k, r[self.index])


def sampled_stretches(t_s: Sequence[float]) -> Tuple[float, str, List[Stretch]]:
    """``(tau0_s, sampling, stretches)``: the sample interval, how the times lie (``even``, ``stretches``,
    ``resampled``: module doc), and the evenly sampled stretches in time order."""
    t = np.asarray(t_s, dtype=float)
    if t.ndim != 1 or len(t) < 2:
        raise ValueError(f"need at least 2 sample times, got {t.size}")
    if not np.all(np.isfinite(t)):
        raise ValueError("sample times must be finite")
    steps = np.diff(t)
    if np.any(steps <= 0.0):
        raise ValueError(f"sample times must increase; they do not after sample {int(np.argmax(steps <= 0.0))}")
    tau0 = float(np.median(steps))
    k = np.round((t - t[0]) / tau0).astype(np.int64)
    off = np.abs(t - t[0] - k * tau0)
    on_grid = bool(np.all(off <= _GRID_TOLERANCE * tau0) and np.all(np.diff(k) >= 1))
    if on_grid:
        index = np.arange(len(t))
    else:
        # the nearest sample to each grid point (within half a step, by construction of the rounding)
        order = np.lexsort((off, k))
        first = np.ones(len(order), dtype=bool)
        first[1:] = k[order][1:] != k[order][:-1]
        index = np.sort(order[first])
    missing = np.diff(k[index]) - 1
    cuts = np.nonzero(missing > FILL_MAX_SAMPLES)[0] + 1
    stretches = [Stretch(part, k[part]) for part in np.split(index, cuts)]
    if not on_grid or np.any((missing > 0) & (missing <= FILL_MAX_SAMPLES)):
        sampling = "resampled"
    else:
        sampling = "even" if len(stretches) == 1 else "stretches"
    return tau0, sampling, stretches


# -- the deviation -----------------------------------------------------------------------------------------

@lru_cache(maxsize=4096)
def _edf(alpha: int, m: int, n_phase: int) -> float:
    """Greenhall's equivalent degrees of freedom of the overlapping Allan variance at ``m`` from
    ``n_phase`` phase points (``n + 1`` for ``n`` averaged samples)."""
    return float(_allantools().edf_greenhall(alpha=alpha, d=2, m=m, N=n_phase, overlapping=True))


def _octaves(longest: int) -> List[int]:
    """m = 1, 2, 4, ... while a stretch of ``longest`` samples holds two second differences (n > 2 m; allantools
    drops a tau with only one)."""
    ms, m = [], 1
    while 2 * m < longest:
        ms.append(m)
        m *= 2
    return ms


@dataclass(frozen=True)
class AllanVariances:
    """The pooled overlapping Allan variances at ``m`` and the stretch lengths behind each."""

    m: np.ndarray
    avar: np.ndarray
    lengths: Tuple[Tuple[int, ...], ...]

    def edf(self, alphas: Sequence[int]) -> np.ndarray:
        """Degrees of freedom at each m for the noise type ``alphas[i]``: the stretches' summed."""
        return np.array([sum(_edf(int(a), int(m), n + 1) for n in lens if n > 2 * m)
                         for a, m, lens in zip(alphas, self.m, self.lengths)])


def allan_variances(parts: Sequence[np.ndarray], tau0: float) -> AllanVariances:
    """The overlapping Allan variances (rad^2) at octave m of the evenly sampled series ``parts`` (each
    sampled every ``tau0`` s), pooled: each tau's squared differences summed over the parts long enough."""
    lengths = [len(p) for p in parts]
    ms = _octaves(max(lengths))
    sums, counts = np.zeros(len(ms)), np.zeros(len(ms))
    for part in parts:
        usable = [i for i, m in enumerate(ms) if len(part) > 2 * m]
        if not usable:
            continue
        taus, dev, _err, n = _allantools().oadev(part, rate=1.0 / tau0, data_type="freq",
                                                 taus=np.array([ms[i] * tau0 for i in usable]))
        for tau, d, count in zip(taus, dev, n):
            i = ms.index(int(round(tau / tau0)))
            sums[i] += count * d * d
            counts[i] += count
    return AllanVariances(np.array(ms, dtype=float), sums / counts, tuple(tuple(lengths) for _ in ms))


def _basis(m: np.ndarray, tau0: float) -> np.ndarray:
    """The three terms' Allan variances per unit variance coefficient (module doc), columns W^2, N^2, B^2."""
    return np.column_stack([1.0 / m, tau0 * (2.0 * m * m + 1.0) / (6.0 * m), np.full(len(m), FLICKER_FLOOR ** 2)])


def terms_basis(m: np.ndarray, tau0: float) -> np.ndarray:
    """``(len(m), 3, 2)``: per tau and term, its Allan variance per unit coefficient (:func:`_basis`) and
    its noise type (allantools' alpha, :data:`_ALPHAS`); the alpha rides along so that a dropped column
    takes its noise type away."""
    return np.stack([_basis(m, tau0), np.broadcast_to(np.array(_ALPHAS, dtype=float), (len(m), 3))], axis=2)


# -- the fit -----------------------------------------------------------------------------------------------

def _fit(variances: AllanVariances, basis: np.ndarray) -> Tuple[NoiseLikelihood, float, np.ndarray]:
    """The maximum-likelihood fit of the columns ``basis``; the noise type behind each tau's degrees of
    freedom follows the fitted model (its dominant term), iterated."""
    alphas = [0] * len(variances.m)
    c = None
    for _ in range(4):
        lik = NoiseLikelihood(variances.avar, basis[:, :, 0], variances.edf(alphas))
        best, c = lik.best(start=c)
        new = [int(basis[0, i, 1]) for i in np.argmax(lik.x * c, axis=1)]
        if new == alphas:
            break
        alphas = new
    return lik, best, c


def fit_noise_terms(variances: AllanVariances, tau0: float,
                    quantization_rad: Optional[float] = None) -> Tuple[NoiseTerms, np.ndarray]:
    """The three terms by maximum likelihood with profile intervals (module doc), and the degrees of
    freedom the fit settled on per tau.  A null term leaves the model (the least significant first) and
    the others are fitted again without it, keeping the interval it had when it left.  Fewer than 4 taus:
    nothing fitted (every term ``None``)."""
    q_part = None if quantization_rad is None else float(quantization_rad) / math.sqrt(12.0)
    if len(variances.m) < 4 or not np.all(variances.avar > 0.0):
        empty = NoiseTerm(None, None)
        return NoiseTerms(empty, empty, empty, q_part), variances.edf([0] * len(variances.m))
    full = terms_basis(variances.m, tau0)
    keep = [0, 1, 2]
    terms: Dict[int, NoiseTerm] = {}
    while True:
        lik, best, c = _fit(variances, full[:, keep, :])
        found = {}
        for j, term in enumerate(keep):
            lo, hi, stat = profile_interval(lik, j, best, c)
            unit = lik.scale[j]  # scaled coefficient -> variance coefficient; sqrt -> the term's unit
            value = None if lo <= 0.0 else math.sqrt(c[j] * unit)
            found[term] = (stat, NoiseTerm(value, (math.sqrt(lo * unit), math.sqrt(hi * unit))))
        null = [term for term in keep if found[term][1].null]
        if not null or len(keep) == 1:
            terms.update({term: found[term][1] for term in keep})
            break
        weakest = min(null, key=lambda term: found[term][0])
        terms[weakest] = found[weakest][1]
        keep.remove(weakest)
    return NoiseTerms(terms[0], terms[1], terms[2], q_part), lik.nu


def noise_key_values(noise_terms: Sequence[Dict[str, Any]], prefix: str = "residual") -> Dict[str, float]:
    """The noise terms of :meth:`ResidualNoise.to_json` as flat ``/diagnostics`` keys, units in the names.

    Angle ``i`` (1, 2): ``{prefix}{i}_white_rad``, ``..._bias_random_walk_rad_per_sqrt_s``,
    ``..._bias_instability_rad`` (a null term leaves its value out), each interval as
    ``..._ci95_low``/``_high`` (an unbounded end left out), ``..._quantization_part_rad``.
    """
    out: Dict[str, float] = {}
    for i, terms in enumerate(noise_terms, start=1):
        for key, value in terms.items():
            name = f"{prefix}{i}_{key}"
            if key.endswith("_ci95"):
                for end, bound in zip(("low", "high"), value or ()):
                    if bound is not None:
                        out[f"{name}_{end}"] = float(bound)
            elif value is not None:
                out[name] = float(value)
    return out


def noise_terms_text(noise_terms: Sequence[Dict[str, Any]]) -> str:
    """One line for a verdict table: each angle's terms with their 95% intervals, ``null (< upper)`` if null."""

    def term(d: Dict[str, Any], key: str, unit: str) -> str:
        ci = d.get(key + "_ci95") or [None, None]
        high = "inf" if ci[1] is None else f"{ci[1]:.2g}"
        if d.get(key) is None:
            return f"null (< {high}) {unit}" if d.get(key + "_ci95") else "null"
        return f"{d[key]:.3g} [{ci[0]:.2g}, {high}] {unit}"

    return "; ".join(
        f"alpha{i}: white {term(d, 'white_rad', 'rad')}, "
        f"walk {term(d, 'bias_random_walk_rad_per_sqrt_s', 'rad/sqrt(s)')}, "
        f"instability {term(d, 'bias_instability_rad', 'rad')}" for i, d in enumerate(noise_terms, start=1))


def allan_deviation(variances: AllanVariances, edf: np.ndarray, tau0: float) -> AllanDeviation:
    """The deviations with their 95% chi^2 intervals (allantools.confidence_interval) for ``edf``."""
    dev = np.sqrt(variances.avar)
    lo, hi = zip(*(_allantools().confidence_interval(float(d), float(e), ci=LEVEL) for d, e in zip(dev, edf)))
    return AllanDeviation(tuple(float(m * tau0) for m in variances.m), tuple(map(float, dev)),
                          tuple(map(float, lo)), tuple(map(float, hi)), tuple(map(float, edf)))


def residual_noise(t_s: Sequence[float], residuals_rad: Any,
                   quantization_rad: Optional[float] = None) -> ResidualNoise:
    """Every angle's Allan deviation and noise terms.

    ``t_s``: sample times, s, increasing (irregular and with gaps allowed); ``residuals_rad``: one series
    (n,) or one per angle (n, k), rad; ``quantization_rad``: the readout's known step, if any.
    """
    r = np.asarray(residuals_rad, dtype=float)
    if r.ndim == 1:
        r = r[:, None]
    if r.ndim != 2 or r.shape[0] != len(t_s):
        raise ValueError(f"residuals_rad must hold one value per sample time ({len(t_s)}), got shape {r.shape}")
    if not np.all(np.isfinite(r)):
        raise ValueError("residuals_rad must be finite")
    if quantization_rad is not None and not (math.isfinite(quantization_rad) and quantization_rad >= 0.0):
        raise ValueError(f"quantization_rad must be a finite number >= 0, got {quantization_rad!r}")
    tau0, sampling, parts = sampled_stretches(t_s)
    adevs, terms = [], []
    for i in range(r.shape[1]):
        variances = allan_variances([p.values(r[:, i]) for p in parts], tau0)
        fitted, edf = fit_noise_terms(variances, tau0, quantization_rad)
        adevs.append(allan_deviation(variances, edf, tau0))
        terms.append(fitted)
    return ResidualNoise(tuple(adevs), tuple(terms), sampling, tau0)

"""Statistics over an ensemble of stochastic runs (SPEC §13; issue 32, "Ensembles and
statistics"): runs that differ only in their ``seed``, or any other set of repeated runs.

The statistics, each with its confidence interval:

- :func:`proportion_interval`: a probability ``p = k/n`` (e.g. of ending trapped) with the Wilson
  score interval or the exact Clopper–Pearson interval;
- :func:`mean_interval`: the mean of a sample (e.g. the lateral shifts ``delta x``) with the
  Student-t interval or a bootstrap interval (BCa);
- :func:`kaplan_meier`: a survival curve ``S(t) = P(T > t)`` from right-censored times (a run
  that ends still held on the obstacle has a residence time *longer* than what it shows), with
  Greenwood's variance and a pointwise band, and its median with the band's interval.

What the times are, per run (:class:`CensoredTimes`, durations in ``T`` and whether each was
observed to end):

- :func:`residence_times`: from the first to the last obstacle contact frame
  (:func:`~fiberrs.analysis.residence_time`); censored when the fiber is still in contact at
  the last frame (:func:`~fiberrs.analysis.leave_frame` is ``None``). Runs that never touched an
  obstacle were never at risk and are left out.
- :func:`first_passage_times`: the first frame at which every bead of the fiber lies ``depth``
  below the lowest obstacle surface (:func:`first_passage_time`); censored at the last frame
  when it never gets there.

Both are frame times: they are known to one frame spacing (a Brownian path has no smooth
interpolant between frames, so :mod:`fiberrs.analysis.events` does not apply).

The outcome of a run is the one classifier :func:`~fiberrs.analysis.classify` (via
:func:`~fiberrs.analysis.summary`), here or in a sweep's table. Under thermal noise the
centre-of-mass speed from frame differences is mostly noise, so its ``speed_tol`` must exceed
the noise's (pass it with ``summary_options``; :func:`run_table`).

:func:`ensemble_table` groups a run table (a sweep's :attr:`~fiberrs.sweep.SweepResult.table`,
or :func:`run_table` of results) by parameter columns and gives one row of statistics per
group. The plots are :func:`fiberrs.plotting.plot_survival`,
:func:`fiberrs.plotting.plot_shift_distribution` and :func:`fiberrs.plotting.plot_trapping_map`
with ``interval=True``. Units: times in ``T``, lengths in ``L`` (or the scene's units).
"""

from __future__ import annotations

import inspect
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np
from numpy.typing import NDArray
from scipy import stats

from .._dependencies import import_optional
from ..model.errors import ConfigError, record
from .observables import (
    ResultLike,
    _all_positions,
    _obstacles,
    _times,
    cached_contacts,
    contact_mask,
    fiber_slice,
    residence_time,
    summary,
)
from .sweep_tables import as_table

if TYPE_CHECKING:
    import pandas as pd

__all__ = [
    "CensoredTimes",
    "MeanInterval",
    "ProportionInterval",
    "SurvivalCurve",
    "ensemble_table",
    "first_passage_time",
    "first_passage_times",
    "kaplan_meier",
    "mean_interval",
    "proportion_interval",
    "residence_times",
    "run_row",
    "run_table",
    "shift_values",
    "survival_curves",
    "table_times",
]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

#: The methods of :func:`proportion_interval` and :func:`mean_interval`.
PROPORTION_METHODS = ("wilson", "clopper-pearson")
MEAN_METHODS = ("t", "bootstrap")
#: The transforms of the Kaplan–Meier band (:func:`kaplan_meier`).
SURVIVAL_TRANSFORMS = ("log-log", "plain")


def _confidence(confidence: float) -> float:
    """``confidence`` checked to lie in ``(0, 1)``; returns the normal quantile
    ``z = Phi^-1(1 - (1 - confidence)/2)``."""
    c = float(confidence)
    if not math.isfinite(c) or not 0.0 < c < 1.0:
        raise ConfigError(record("confidence", "must lie in (0, 1)", confidence))
    return float(stats.norm.ppf(0.5 + 0.5 * c))


def _choice(name: str, value: str, allowed: Sequence[str]) -> str:
    if value not in allowed:
        raise ConfigError(record(name, f"must be one of {', '.join(map(repr, allowed))}", value))
    return value


# ----------------------------------------------------------------------------------------------
# A probability
# ----------------------------------------------------------------------------------------------


class ProportionInterval(NamedTuple):
    """A probability estimated from ``successes`` of ``trials``: ``estimate = successes /
    trials`` and the interval ``[low, high]`` at ``confidence`` by ``method``."""

    successes: int
    trials: int
    estimate: float
    low: float
    high: float
    confidence: float
    method: str


def _count(name: str, value: Any, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise ConfigError(record(name, f"must be an integer >= {minimum}", value))
    return int(value)


def proportion_interval(
    successes: int, trials: int, *, confidence: float = 0.95, method: str = "wilson"
) -> ProportionInterval:
    """A binomial probability ``p = k/n`` with its confidence interval.

    ``method="wilson"`` (the default) is the Wilson score interval, the ``p`` whose score test
    ``|k/n - p| <= z sqrt(p(1-p)/n)`` accepts, ``z = Phi^-1(1 - (1 - confidence)/2)``:

    .. math::

        \\frac{\\hat p + z^2/2n}{1 + z^2/n} \\pm \\frac{z}{1 + z^2/n}
        \\sqrt{\\frac{\\hat p(1-\\hat p)}{n} + \\frac{z^2}{4n^2}},

    with the ends at ``k = 0`` and ``k = n`` set to exactly 0 and 1. Its coverage is close to
    ``confidence`` on average over ``p`` even for small ``n`` (Brown, Cai & DasGupta 2001).
    ``method="clopper-pearson"`` is the exact interval from the beta quantiles,
    ``[B(a/2; k, n-k+1), B(1-a/2; k+1, n-k)]``, ``a = 1 - confidence``: coverage at least
    ``confidence`` for every ``p`` (conservative). Both are scipy's
    ``binomtest(k, n).proportion_ci(confidence, method)`` (``"wilson"``, ``"exact"``).

    Parameters
    ----------
    successes
        ``k``: runs with the outcome (an integer in ``[0, trials]``).
    trials
        ``n``: runs (an integer >= 1).
    confidence
        the interval's confidence level, in ``(0, 1)``.
    method
        ``"wilson"`` or ``"clopper-pearson"``.

    Returns
    -------
    ProportionInterval

    Raises
    ------
    ConfigError
        naming the parameter out of its range.

    Examples
    --------
    >>> p = proportion_interval(3, 8)
    >>> round(p.estimate, 3), round(p.low, 3), round(p.high, 3)
    (0.375, 0.137, 0.694)
    >>> round(proportion_interval(0, 8, method="clopper-pearson").high, 3)
    0.369
    >>> proportion_interval(9, 8)
    Traceback (most recent call last):
        ...
    fiberrs.model.errors.ConfigError: successes: must be an integer in [0, trials = 8], got 9
    """
    n = _count("trials", trials, 1)
    k = _count("successes", successes, 0)
    if k > n:
        raise ConfigError(record("successes", f"must be an integer in [0, trials = {n}]", k))
    z = _confidence(confidence)
    _choice("method", method, PROPORTION_METHODS)
    p = k / n
    if method == "wilson":
        denom = 2.0 * (n + z * z)
        center = (2.0 * n * p + z * z) / denom
        half = z * math.sqrt(z * z + 4.0 * n * p * (1.0 - p)) / denom
        low, high = center - half, center + half
    else:
        alpha = 1.0 - float(confidence)
        low = float(stats.beta.ppf(alpha / 2, k, n - k + 1)) if k > 0 else 0.0
        high = float(stats.beta.ppf(1 - alpha / 2, k + 1, n - k)) if k < n else 1.0
    if k == 0:
        low = 0.0
    if k == n:
        high = 1.0
    return ProportionInterval(k, n, p, max(0.0, low), min(1.0, high), float(confidence), method)


# ----------------------------------------------------------------------------------------------
# A mean
# ----------------------------------------------------------------------------------------------


class MeanInterval(NamedTuple):
    """The mean of ``n`` values with the interval ``[low, high]`` at ``confidence`` by
    ``method``; ``std`` is the sample standard deviation (``ddof = 1``), in the values' units."""

    n: int
    mean: float
    std: float
    low: float
    high: float
    confidence: float
    method: str


def _values(name: str, values: Any) -> FloatArray:
    try:
        v = np.asarray(values, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise ConfigError(
            record(name, "must be a sequence of numbers", type(values).__name__)
        ) from None
    if not np.all(np.isfinite(v)):
        raise ConfigError(record(name, "must be finite (drop the NaN of undefined runs)", values))
    return v


def mean_interval(
    values: Iterable[float] | FloatArray,
    *,
    confidence: float = 0.95,
    method: str = "t",
    n_resamples: int = 9999,
    seed: int = 0,
) -> MeanInterval:
    """The sample mean ``xbar`` of ``values`` with a confidence interval for the true mean.

    ``method="t"``: ``xbar +- t_{n-1} s / sqrt(n)`` with ``s`` the sample standard deviation and
    ``t_{n-1}`` the Student quantile at ``1 - (1 - confidence)/2`` (exact for normal values,
    asymptotically right for any with a finite variance). ``method="bootstrap"``: the
    percentile interval, the ``(1 - confidence)/2`` and ``(1 + confidence)/2`` quantiles of the
    means of ``n_resamples`` resamples (with replacement) drawn with ``seed`` (Efron &
    Tibshirani 1993, §13.3), for skewed distributions. With all values equal the interval is
    that value.

    Parameters
    ----------
    values
        the sample (finite numbers, at least two).
    confidence
        the interval's confidence level, in ``(0, 1)``.
    method
        ``"t"`` or ``"bootstrap"``.
    n_resamples, seed
        the bootstrap's resamples (an integer >= 100) and its random seed.

    Returns
    -------
    MeanInterval

    Examples
    --------
    >>> m = mean_interval([0.1, 0.3, 0.2, 0.4])
    >>> round(m.mean, 3), round(m.low, 3), round(m.high, 3)
    (0.25, 0.045, 0.455)
    >>> mean_interval([1.0])
    Traceback (most recent call last):
        ...
    fiberrs.model.errors.ConfigError: values: must hold at least 2 values, got 1
    """
    v = _values("values", values)
    if v.size < 2:
        raise ConfigError(record("values", "must hold at least 2 values", int(v.size)))
    _confidence(confidence)
    _choice("method", method, MEAN_METHODS)
    n = int(v.size)
    mean = float(v.mean())
    std = float(v.std(ddof=1))
    if method == "t" or std == 0.0:
        half = float(stats.t.ppf(0.5 + 0.5 * float(confidence), n - 1)) * std / math.sqrt(n)
        low, high = mean - half, mean + half
    else:
        reps = _count("n_resamples", n_resamples, 100)
        rng = np.random.default_rng(_count("seed", seed, 0))
        means = np.concatenate(
            [v[rng.integers(0, n, size=(m, n))].mean(axis=1) for m in _chunks(reps, n)]
        )
        alpha = 1.0 - float(confidence)
        low, high = (float(q) for q in np.quantile(means, [alpha / 2, 1 - alpha / 2]))
    return MeanInterval(n, mean, std, low, high, float(confidence), method)


def _chunks(total: int, n: int, entries: int = 4_000_000) -> list[int]:
    """``total`` resamples of ``n`` values in chunks of at most ``entries`` indices."""
    per = max(1, entries // max(n, 1))
    return [min(per, total - i) for i in range(0, total, per)]


# ----------------------------------------------------------------------------------------------
# Censored times: Kaplan-Meier
# ----------------------------------------------------------------------------------------------


class CensoredTimes(NamedTuple):
    """Right-censored times: ``durations`` ``(n,)`` (units of ``T``) and ``observed`` ``(n,)``:
    ``True`` where the event was seen at that time, ``False`` where the run ended first (the
    true time is longer)."""

    durations: FloatArray
    observed: BoolArray


@dataclass(frozen=True)
class SurvivalCurve:
    """The Kaplan–Meier estimate of ``S(t) = P(T > t)``, a step function that is right-
    continuous and drops at each event time.

    ``time`` ``(m,)`` the distinct event times, increasing; at each: ``n_at_risk`` (durations
    ``>= time``), ``n_events``, ``survival`` (``S`` just after ``time``), ``std_error``
    (Greenwood) and the pointwise band ``[low, high]`` at ``confidence``. ``S = 1`` before
    ``time[0]``. ``censored_times``: the censored durations, increasing; ``n`` durations in
    all, ``n_observed`` of them events.
    """

    time: FloatArray
    n_at_risk: NDArray[np.int64]
    n_events: NDArray[np.int64]
    survival: FloatArray
    std_error: FloatArray
    low: FloatArray
    high: FloatArray
    censored_times: FloatArray
    n: int
    n_observed: int
    confidence: float
    transform: str
    #: The largest duration (an event or a censoring): the curve is known up to here.
    t_max: float

    def at(self, t: float | Iterable[float] | FloatArray) -> FloatArray:
        """``S(t)`` at the times ``t`` (``T``): 1 before the first event, the step's value
        after (``nan`` beyond :attr:`t_max`, where the data say nothing)."""
        tt = np.asarray(t, dtype=float)
        idx = np.searchsorted(self.time, tt, side="right") - 1
        steps = np.concatenate([[1.0], self.survival])
        s = steps[idx + 1]
        return np.where(tt > self.t_max, np.nan, s)

    def quantile(self, q: float = 0.5) -> tuple[float, float, float]:
        """The time by which a fraction ``q`` of the events has happened, ``S(t) <= 1 - q``
        first (``q = 0.5``: the median), with its interval from the band (the first time the
        band's upper and lower edges fall to ``1 - q``; Brookmeyer & Crowley 1982): ``(low,
        estimate, high)`` in ``T``, ``inf`` where the curve (or its band) does not get there
        within the data."""
        qq = float(q)
        if not math.isfinite(qq) or not 0.0 < qq < 1.0:
            raise ConfigError(record("q", "must lie in (0, 1)", q))
        level = 1.0 - qq

        def first(curve: FloatArray) -> float:
            below = np.flatnonzero(curve <= level + 1e-12)
            return float(self.time[below[0]]) if below.size else math.inf

        return first(self.low), first(self.survival), first(self.high)

    @property
    def median(self) -> float:
        """The median time (``T``; ``inf`` if ``S`` stays above 1/2 within the data)."""
        return self.quantile(0.5)[1]


def _censored(durations: Any, observed: Any) -> CensoredTimes:
    d = _values("durations", durations)
    if np.any(d < 0.0):
        raise ConfigError(record("durations", "must be >= 0", float(d.min())))
    try:
        o = np.asarray(observed, dtype=bool).reshape(-1)
    except (TypeError, ValueError):
        raise ConfigError(record("observed", "must be a sequence of booleans", observed)) from None
    if o.shape != d.shape:
        raise ConfigError(
            record("observed", f"must hold one flag per duration ({d.size})", int(o.size))
        )
    return CensoredTimes(d, o)


def kaplan_meier(
    durations: Iterable[float] | FloatArray | CensoredTimes,
    observed: Iterable[bool] | BoolArray | None = None,
    *,
    confidence: float = 0.95,
    transform: str = "log-log",
) -> SurvivalCurve:
    """The Kaplan–Meier estimate of the survival ``S(t) = P(T > t)`` of right-censored times,
    with Greenwood's variance and a pointwise confidence band.

    At the distinct event times ``t_j``, with ``n_j`` durations ``>= t_j`` at risk and ``d_j``
    events (an event and a censoring at the same time: the event first, the usual convention),

    .. math::

        \\hat S(t) = \\prod_{t_j \\le t}\\Big(1 - \\frac{d_j}{n_j}\\Big), \\qquad
        \\widehat{\\mathrm{Var}}\\,\\hat S(t) = \\hat S(t)^2
        \\sum_{t_j \\le t} \\frac{d_j}{n_j (n_j - d_j)} \\quad\\text{(Greenwood)}.

    The band at ``confidence`` (``z = Phi^-1(1 - (1 - confidence)/2)``): ``"log-log"``
    (default; Kalbfleisch & Prentice) ``S^{exp(+-z sigma)}`` with ``sigma^2 =
    sum d_j/(n_j(n_j - d_j)) / (log S)^2``, which stays inside ``[0, 1]`` and covers better for
    small samples; ``"plain"`` ``S +- z se`` clipped to ``[0, 1]``. Where ``S = 0`` (the last
    duration at risk is an event) the variance is undefined and ``std_error``, ``low`` and
    ``high`` are 0.

    Parameters
    ----------
    durations
        the times (``T``, finite, ``>= 0``), or a :class:`CensoredTimes` (then ``observed`` is
        omitted).
    observed
        one flag per duration: ``True`` for an event, ``False`` for a censored time (default:
        all events).
    confidence
        the band's confidence level, in ``(0, 1)``.
    transform
        ``"log-log"`` or ``"plain"``.

    Returns
    -------
    SurvivalCurve

    Examples
    --------
    Six times, two censored (``+``): 1, 2, 2+, 3, 4+, 5.

    >>> km = kaplan_meier([1, 2, 2, 3, 4, 5], [True, True, False, True, False, True])
    >>> km.time.tolist(), km.n_at_risk.tolist()
    ([1.0, 2.0, 3.0, 5.0], [6, 5, 3, 1])
    >>> [round(float(s), 4) for s in km.survival]  # 5/6, 5/6 * 4/5, 2/3 * 2/3, 0
    [0.8333, 0.6667, 0.4444, 0.0]
    >>> round(float(km.std_error[2]), 4)  # 4/9 sqrt(1/30 + 1/20 + 1/6) = 2/9
    0.2222
    >>> km.median
    3.0
    """
    if isinstance(durations, CensoredTimes):
        if observed is not None:
            raise ConfigError(record("observed", "must be omitted with CensoredTimes"))
        times = durations
    else:
        d = np.asarray(list(durations) if not isinstance(durations, np.ndarray) else durations)
        times = _censored(d, np.ones(d.shape, bool) if observed is None else observed)
    z = _confidence(confidence)
    _choice("transform", transform, SURVIVAL_TRANSFORMS)
    d, o = times.durations, times.observed
    n = int(d.size)
    if n == 0:
        raise ConfigError(record("durations", "must hold at least one time", 0))
    t_event = np.unique(d[o])
    at_risk = n - np.searchsorted(np.sort(d), t_event, side="left")
    events = np.array([int(np.sum(o & (d == t))) for t in t_event], dtype=np.int64)
    surv: FloatArray = np.cumprod(1.0 - events / at_risk).astype(np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        terms = np.where(at_risk > events, events / (at_risk * (at_risk - events)), np.inf)
        green = np.cumsum(terms)
        se = surv * np.sqrt(green)
        if transform == "plain":
            low, high = surv - z * se, surv + z * se
        else:
            sigma = np.sqrt(green) / np.abs(np.log(surv))
            low, high = surv ** np.exp(z * sigma), surv ** np.exp(-z * sigma)
    zero = surv <= 0.0
    se = np.where(zero, 0.0, se)
    low = np.clip(np.where(zero, 0.0, low), 0.0, 1.0)
    high = np.clip(np.where(zero, 0.0, high), 0.0, 1.0)
    return SurvivalCurve(
        time=t_event.astype(float),
        n_at_risk=at_risk.astype(np.int64),
        n_events=events,
        survival=surv,
        std_error=se,
        low=low,
        high=high,
        censored_times=np.sort(d[~o]).astype(float),
        n=n,
        n_observed=int(o.sum()),
        confidence=float(confidence),
        transform=transform,
        t_max=float(d.max()),
    )


# ----------------------------------------------------------------------------------------------
# Times of runs
# ----------------------------------------------------------------------------------------------


def residence_times(runs: Iterable[ResultLike], *, fiber: int | None = None) -> CensoredTimes:
    """The residence times on the obstacles of an ensemble of runs, right-censored.

    For each run that touched an obstacle: the duration from its first to its last contact
    frame (:func:`~fiberrs.analysis.residence_time`, ``T``), observed if the fiber left before
    the last frame, censored if it is still in contact there (its residence is longer). Runs
    that never touched an obstacle are left out (never at risk). ``fiber`` as in
    :func:`~fiberrs.analysis.contact_mask`.
    """
    durations: list[float] = []
    observed: list[bool] = []
    for res in runs:
        with cached_contacts(res):
            rt = residence_time(res, fiber)
            if rt is None:
                continue
            durations.append(rt)
            observed.append(not bool(contact_mask(res, fiber)[-1]))
    return CensoredTimes(np.asarray(durations, dtype=float), np.asarray(observed, dtype=bool))


def first_passage_time(
    res: ResultLike, depth: float = 0.0, *, fiber: int | None = None
) -> tuple[float, bool]:
    """When the fiber has passed the obstacles: the first frame at which every bead centre of
    the fiber lies at least ``depth`` (units of ``L``) below the lowest obstacle bead surface,
    ``y_i <= min_O (y_O - a_O) - depth`` (gravity along ``-y``; ``depth = 0`` is the
    criterion by which :func:`~fiberrs.analysis.classify` sees a fiber that has passed).

    Parameters
    ----------
    res
        a run (:class:`fiberrs.Result`, or any :class:`~fiberrs.analysis.ResultLike`).
    depth
        how far below the lowest obstacle surface (``L``; negative: above it).
    fiber
        which fiber of a scene (default: the only one).

    Returns
    -------
    tuple of (float, bool)
        ``(time, observed)``: the time since the first frame (``T``) and ``True``, or the
        run's duration and ``False`` (censored) when the fiber never got there. A frame time:
        the passage happened in the frame interval before it.

    Raises
    ------
    ConfigError
        if ``depth`` is not a finite number.
    ValueError
        if the run has no obstacle.
    """
    dep = float(depth)
    if not math.isfinite(dep):
        raise ConfigError(record("depth", "must be a finite number (L)", depth))
    obs, rad = _obstacles(res)
    if obs.shape[0] == 0:
        raise ValueError("no first passage below the obstacles: the run has no obstacle")
    level = float(np.min(obs[:, 1] - rad)) - dep
    t = _times(res)
    top = _all_positions(res)[:, fiber_slice(res, fiber), 1].max(axis=1)
    below = np.flatnonzero(top <= level)
    if below.size:
        return float(t[below[0]] - t[0]), True
    return float(t[-1] - t[0]), False


def first_passage_times(
    runs: Iterable[ResultLike], depth: float = 0.0, *, fiber: int | None = None
) -> CensoredTimes:
    """:func:`first_passage_time` of every run (``T``), right-censored: for
    :func:`kaplan_meier`."""
    pairs = [first_passage_time(res, depth, fiber=fiber) for res in runs]
    return CensoredTimes(
        np.asarray([p[0] for p in pairs], dtype=float), np.asarray([p[1] for p in pairs], bool)
    )


# ----------------------------------------------------------------------------------------------
# Tables
# ----------------------------------------------------------------------------------------------


def run_row(
    res: ResultLike,
    *,
    depth: float | None = None,
    summary_options: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """One row of a run table for one result: ``status`` (``res.status``, default
    ``"completed"``), the keys of :func:`~fiberrs.analysis.summary` (``outcome``,
    ``first_contact_time``, ``leave_time``, ``residence_time``, ``shift_delta_x``, ...;
    ``friction=False`` unless ``summary_options`` says otherwise, which also passes
    ``speed_tol``, ``window``, ... to the classifier) and, with ``depth`` (``L``),
    ``first_passage_time`` and ``first_passage_observed`` (:func:`first_passage_time`).

    Raises
    ------
    ConfigError
        naming ``summary_options`` for a key :func:`~fiberrs.analysis.summary` does not take,
        or ``res`` for a result of several fibers without ``fiber`` in ``summary_options``.
    """
    options = {"friction": False, **(summary_options or {})}
    allowed = [p for p in inspect.signature(summary).parameters if p != "res"]
    for key in options:
        if key not in allowed:
            raise ConfigError(
                record("summary_options", f"keys must be among {', '.join(allowed)}", key)
            )
    summ = summary(res, **options)
    if isinstance(summ, list):
        raise ConfigError(
            record("res", "must be a one-fiber run (or pass fiber= in summary_options)")
        )
    row: dict[str, Any] = {"status": getattr(res, "status", "completed"), **summ}
    if depth is not None:
        t, seen = first_passage_time(res, depth, fiber=options.get("fiber"))
        row.update(first_passage_time=t, first_passage_observed=seen)
    return row


def run_table(
    runs: Iterable[ResultLike] | Mapping[Any, ResultLike],
    *,
    depth: float | None = None,
    summary_options: Mapping[str, Any] | None = None,
) -> pd.DataFrame:
    """A run table of results with the columns of a sweep's table that
    :func:`ensemble_table` reads: one row per run (:func:`run_row`), after ``run`` (the
    position, or the key of a mapping) and the scalar parameters of ``res.case`` (a Case or
    Scene: ``kT``, ``seed``, ...). Run files: load them first (``fiberrs.load``)."""
    pd = import_optional("pandas")

    items = list(runs.items()) if isinstance(runs, Mapping) else list(enumerate(runs))
    rows = []
    for key, res in items:
        row: dict[str, Any] = {"run": key}
        case: Any = getattr(res, "case", None)
        if case is not None and hasattr(case, "parameters"):
            params = case.parameters()
            row.update({k: v for k, v in params.items() if np.isscalar(v) or v is None})
        row.update(run_row(res, depth=depth, summary_options=summary_options))
        rows.append(row)
    return pd.DataFrame(rows)


def _number(v: Any) -> float:
    try:
        f = float(v)
    except (TypeError, ValueError):
        return math.nan
    return f


def shift_values(table: Any) -> FloatArray:
    """The lateral shifts ``shift_delta_x`` (``L``) of the completed runs of a run table that
    glided off the obstacle (outcome ``"glided"``, a finite shift): the sample of
    :func:`ensemble_table`'s shift statistics. (A trapped run's summary holds a shift of 0,
    which is not a shift of the distribution.)"""
    df = as_table(table)
    if "status" in df:
        df = df[df["status"].to_numpy(dtype=object) == "completed"]
    if "shift_delta_x" not in df or "outcome" not in df or not len(df):
        return np.zeros(0)
    shift = np.array([_number(v) for v in df["shift_delta_x"]], dtype=float)
    glided = df["outcome"].to_numpy(dtype=object) == "glided"
    return shift[glided & np.isfinite(shift)]


def _group_row(
    df: pd.DataFrame, confidence: float, method: str, shift_method: str
) -> dict[str, Any]:
    """The statistics of one ensemble (the rows of one group)."""
    status = df["status"].to_numpy(dtype=object) if "status" in df else None
    done = df if status is None else df[status == "completed"]
    outcome = done["outcome"].to_numpy(dtype=object)
    if any(isinstance(o, list) for o in outcome):
        raise ConfigError(record("table", "must hold one-fiber runs (outcome holds lists)"))
    out: dict[str, Any] = {"n_runs": len(df), "n_completed": len(done)}
    for o in ("trapped", "glided", "no_contact", "undecided"):
        out[f"n_{o}"] = int(np.sum(outcome == o))
    if len(done):
        p = proportion_interval(out["n_trapped"], len(done), confidence=confidence, method=method)
        out.update(p_trapped=p.estimate, p_trapped_low=p.low, p_trapped_high=p.high)
    else:
        out.update(p_trapped=math.nan, p_trapped_low=math.nan, p_trapped_high=math.nan)
    empty = CensoredTimes(np.zeros(0), np.zeros(0, dtype=bool))
    has_contacts = "first_contact_time" in done  # no summary at all if every run failed
    residence = table_times(done, "residence") if has_contacts else empty
    out.update(_survival_columns("residence", residence, confidence))
    if "first_passage_time" in done:
        times = table_times(done, "first_passage")
        out.update(_survival_columns("first_passage", times, confidence))
    shift = shift_values(done)
    out["n_shift"] = int(shift.size)
    if shift.size >= 2:
        m = mean_interval(shift, confidence=confidence, method=shift_method)
        out.update(shift_mean=m.mean, shift_std=m.std, shift_mean_low=m.low, shift_mean_high=m.high)
    else:
        mean = float(shift[0]) if shift.size else math.nan
        out.update(shift_mean=mean, shift_std=math.nan, shift_mean_low=math.nan)
        out["shift_mean_high"] = math.nan
    return out


#: The censored times a run table holds (:func:`table_times`).
TABLE_TIMES = ("residence", "first_passage")


def table_times(table: Any, what: str = "residence") -> CensoredTimes:
    """The right-censored times of the completed runs of a run table (``T``).

    ``what="residence"``: every run that touched an obstacle (a ``first_contact_time``), its
    ``residence_time``, observed where it has a ``leave_time`` (it left), censored where not
    (still in contact at its last frame); as :func:`residence_times` of the results.
    ``what="first_passage"``: the ``first_passage_time`` and ``first_passage_observed``
    columns (:func:`run_table` with ``depth``, or the sweep's ``ensembles(depth=)``), the
    runs with a time.

    Raises
    ------
    ConfigError
        naming ``what`` (not one of :data:`TABLE_TIMES`) or ``table`` (a column missing).
    """
    _choice("what", what, TABLE_TIMES)
    df = as_table(table)
    if "status" in df:
        df = df[df["status"].to_numpy(dtype=object) == "completed"]
    need = (
        ("first_contact_time", "residence_time", "leave_time")
        if what == "residence"
        else ("first_passage_time", "first_passage_observed")
    )
    for col in need:
        if col not in df:
            raise ConfigError(record("table", f"must have a column {col!r} (a run table)"))

    def numbers(col: str) -> FloatArray:
        return np.array([_number(v) for v in df[col]], dtype=float)

    if what == "residence":
        keep = np.isfinite(numbers("first_contact_time"))
        durations = numbers("residence_time")
        observed = np.isfinite(numbers("leave_time"))
    else:
        durations = numbers("first_passage_time")
        keep = np.isfinite(durations)
        observed = np.array([bool(v) for v in df["first_passage_observed"]], dtype=bool)
    return CensoredTimes(durations[keep], observed[keep])


def survival_curves(
    table: Any,
    by: str | None = None,
    what: str = "residence",
    *,
    confidence: float = 0.95,
    transform: str = "log-log",
) -> dict[str, SurvivalCurve]:
    """The Kaplan–Meier curve of the censored times :func:`table_times` of a run table, per
    value of the column ``by`` (labelled ``"by = value"``) or of all its rows (label ``""``):
    for :func:`fiberrs.plotting.plot_survival`. Groups without a time are left out.

    Raises
    ------
    ConfigError
        naming ``by`` (no such column), or as :func:`table_times` and :func:`kaplan_meier`.
    """
    df = as_table(table)
    if by is not None and by not in df:
        raise ConfigError(record("by", "must name a column of the table", by))
    groups = [("", df)] if by is None else [(f"{by} = {k}", g) for k, g in df.groupby(by)]
    out = {}
    for label, group in groups:
        times = table_times(group, what)
        if times.durations.size:
            out[label] = kaplan_meier(times, confidence=confidence, transform=transform)
    return out


def _survival_columns(name: str, times: CensoredTimes, confidence: float) -> dict[str, Any]:
    """``n_NAME`` (at risk), ``n_NAME_observed`` and the Kaplan–Meier median with its
    interval (``NAME_median``, ``_low``, ``_high``; ``inf``: not reached, ``nan``: no run)."""
    out: dict[str, Any] = {
        f"n_{name}": int(times.durations.size),
        f"n_{name}_observed": int(times.observed.sum()),
    }
    if times.durations.size:
        low, median, high = kaplan_meier(times, confidence=confidence).quantile(0.5)
    else:
        low = median = high = math.nan
    out.update({f"{name}_median": median, f"{name}_median_low": low, f"{name}_median_high": high})
    return out


def ensemble_table(
    table: Any,
    by: Sequence[str] | str = (),
    *,
    confidence: float = 0.95,
    method: str = "wilson",
    shift_method: str = "t",
) -> pd.DataFrame:
    """One row of statistics per ensemble: the runs of ``table`` grouped by the columns ``by``
    (e.g. every sweep axis but ``seed``; none: one ensemble of every row).

    ``table``: a sweep's :class:`~fiberrs.sweep.SweepResult`, its table or Dataset, or
    :func:`run_table` of results. Only ``completed`` runs count. Columns, after ``by``:

    - ``n_runs``, ``n_completed``, ``n_trapped``, ``n_glided``, ``n_no_contact``,
      ``n_undecided`` (the :func:`~fiberrs.analysis.classify` outcomes);
    - ``p_trapped`` ``= n_trapped / n_completed`` with ``p_trapped_low``, ``p_trapped_high``
      (:func:`proportion_interval`, ``method``). Undecided runs count as not trapped: rerun
      them longer if there are many;
    - ``n_residence`` (runs that touched an obstacle), ``n_residence_observed`` (that left it)
      and the Kaplan–Meier median residence time with its interval, ``residence_median``,
      ``_low``, ``_high`` (``T``; :func:`kaplan_meier`, :meth:`SurvivalCurve.quantile`;
      ``inf`` where more than half are still held at the end);
    - with ``first_passage_time`` and ``first_passage_observed`` columns
      (:func:`run_table` with ``depth``, or the sweep's ``ensembles(depth=)``):
      ``n_first_passage``, ``n_first_passage_observed``, ``first_passage_median``, ``_low``,
      ``_high`` likewise;
    - ``n_shift`` (runs that glided), ``shift_mean``, ``shift_std`` and ``shift_mean_low``,
      ``shift_mean_high`` (:func:`mean_interval`, ``shift_method``; ``L``).

    Parameters
    ----------
    table
        the run table (columns ``status``, ``outcome``, ``first_contact_time``,
        ``leave_time``, ``residence_time``, ``shift_delta_x``; one-fiber runs).
    by
        the columns that define an ensemble (a name or a sequence of names).
    confidence
        the level of every interval, in ``(0, 1)``.
    method
        the interval of ``p_trapped``: ``"wilson"`` or ``"clopper-pearson"``.
    shift_method
        the interval of ``shift_mean``: ``"t"`` or ``"bootstrap"``.

    Returns
    -------
    pandas.DataFrame
        one row per ensemble, in the sorted order of ``by``.

    Raises
    ------
    ConfigError
        naming ``by`` (no such column), ``table`` (no ``outcome`` column, or runs of several
        fibers), ``confidence``, ``method`` or ``shift_method``.

    Examples
    --------
    >>> import pandas as pd
    >>> runs = pd.DataFrame({
    ...     "kT": [1e-3] * 4 + [2e-3] * 4, "seed": [1, 2, 3, 4] * 2,
    ...     "status": ["completed"] * 8,
    ...     "outcome": ["trapped", "glided", "glided", "trapped"] + ["glided"] * 4,
    ...     "first_contact_time": [1.0] * 8,
    ...     "leave_time": [None, 2.0, 2.5, None, 2.0, 2.2, 1.8, 2.4],
    ...     "residence_time": [9.0, 1.0, 1.5, 9.0, 1.0, 1.2, 0.8, 1.4],
    ...     "shift_delta_x": [0.0, 0.2, 0.3, 0.0, 0.2, 0.25, 0.3, 0.35]})
    >>> tab = ensemble_table(runs, by="kT")
    >>> tab[["kT", "n_trapped", "p_trapped", "residence_median", "n_shift"]]
          kT  n_trapped  p_trapped  residence_median  n_shift
    0  0.001          2        0.5               1.5        2
    1  0.002          0        0.0               1.0        4
    """
    df = as_table(table)
    keys = [by] if isinstance(by, str) else list(by)
    for k in keys:
        if k not in df:
            raise ConfigError(record("by", f"must name columns of the table, no column {k!r}"))
    for col in ("outcome",):
        if col not in df:
            raise ConfigError(record("table", f"must have a column {col!r} (a run table)"))
    _confidence(confidence)
    _choice("method", method, PROPORTION_METHODS)
    _choice("shift_method", shift_method, MEAN_METHODS)
    pd = import_optional("pandas")
    rows = []
    if keys:
        for values, group in df.groupby(keys, sort=True, dropna=False):
            vals = values if isinstance(values, tuple) else (values,)
            rows.append(
                {
                    **dict(zip(keys, vals, strict=True)),
                    **_group_row(group, confidence, method, shift_method),
                }
            )
    else:
        rows.append(_group_row(df, confidence, method, shift_method))
    return pd.DataFrame(rows)

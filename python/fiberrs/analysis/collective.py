"""Collective observables of a suspension: many fibers of one run settling through an array of
obstacles.

A suspension run is an ordinary :class:`~fiberrs.Result` of a :class:`~fiberrs.Scene` with
several fibers (e.g. 64 fibers of 32 beads, :func:`fiberrs.suspension.suspension`, falling
through :func:`~fiberrs.geometry.sorting_lattice` cells); units are those of the run: lengths in
``L``, times in ``T = L eta / W``, speeds in each fiber's own ``V_perp``
(:func:`fiberrs.analysis.fiber_v_perp`). Everything here is built on the per-fiber observables
of :mod:`fiberrs.analysis` (SPEC §6.6) and on the contact queries of the Rust core:

- :func:`fiber_table`: one row per fiber (outcome, lateral displacement through the array,
  contact and encounter times, settling speed);
- :func:`encounters`: one row per fiber-fiber encounter (a run of consecutive frames in which
  two fibers are within the repulsion cutoff of each other, SPEC §3.1);
- :func:`suspension_summary`: JSON-serialisable statistics of a run (outcome fractions, the
  mean and spread of the displacement, the settling speed against a single fiber's, encounter
  statistics);
- :func:`sweep_table` and :func:`fiber_rows`: the same over the runs of a
  :class:`~fiberrs.sweep.SweepResult` (e.g. a sweep over the concentration).

Contacts are computed once per result: the obstacle contacts of every bead and frame in one
``res.system.obstacle_contacts`` call and the fiber-fiber contacts in one
``res.system.fiber_contacts_frames`` call (both inside
:func:`fiberrs.analysis.cached_contacts`), never recomputed in Python.

Data flow: geometry -> case -> simulation -> analysis -> collective -> plotting; pandas is
imported on first use (as for :mod:`fiberrs.sweep`).
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from .._dependencies import import_optional
from ..model.errors import ConfigError, record
from . import observables as analysis
from .observables import ResultLike

if TYPE_CHECKING:
    import pandas as pd

__all__ = [
    "ENCOUNTER_COLUMNS",
    "FIBER_COLUMNS",
    "OUTCOMES",
    "encounters",
    "fiber_contacts",
    "fiber_rows",
    "fiber_table",
    "suspension_summary",
    "sweep_table",
]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

#: The outcomes of :func:`fiberrs.analysis.classify`, in the order tables and plots use.
OUTCOMES = ("glided", "trapped", "no_contact", "undecided")

#: The columns of :func:`fiber_table`, in order.
FIBER_COLUMNS = (
    "fiber",
    "n_beads",
    "length",
    "outcome",
    "delta_x",
    "exited",
    "exit_time",
    "shift_delta_x",
    "residence_time",
    "first_contact_time",
    "settling_speed",
    "v_perp",
    "n_encounters",
    "encounter_time",
)

#: The columns of :func:`encounters`, in order.
ENCOUNTER_COLUMNS = (
    "fiber_i",
    "fiber_j",
    "frame_start",
    "frame_end",
    "t_start",
    "t_end",
    "duration",
)


# ----------------------------------------------------------------------------------------------
# Arguments
# ----------------------------------------------------------------------------------------------


def _number(value: Any) -> float:
    """``value`` as a float (NaN for a bool or anything that is not a number)."""
    if isinstance(value, bool):
        return math.nan
    try:
        return float(value)
    except (TypeError, ValueError):
        return math.nan


def _positive(name: str, value: Any, unit: str = "") -> float:
    v = _number(value)
    if not math.isfinite(v) or v <= 0.0:
        raise ConfigError(record(name, f"must be a finite number > 0{unit}", value))
    return v


def _options(theta_tol: Any, speed_tol: Any, window: Any, min_free_time: Any) -> dict[str, float]:
    """The analysis options, checked (:class:`ConfigError` naming the bad one and its range)."""
    tol = _number(theta_tol)
    if not math.isfinite(tol) or not 0.0 < tol < math.pi / 2:
        raise ConfigError(record("theta_tol", "must lie in (0, pi/2) (radians)", theta_tol))
    mft = _number(min_free_time)
    if not math.isfinite(mft) or mft < 0.0:
        raise ConfigError(
            record("min_free_time", "must be a finite number >= 0 (T)", min_free_time)
        )
    return {
        "theta_tol": tol,
        "speed_tol": _positive("speed_tol", speed_tol, " (a fraction of V_perp)"),
        "window": _positive("window", window, " (T)"),
        "min_free_time": mft,
    }


def _exit_height(exit_y: Any) -> float | None:
    """``exit_y`` checked: ``None`` or a finite height in ``L``."""
    if exit_y is None:
        return None
    ey = _number(exit_y)
    if not math.isfinite(ey):
        raise ConfigError(record("exit_y", "must be a finite height (L) or None", exit_y))
    return ey


def _check_result(res: Any, name: str = "res") -> None:
    """A result-like object (:class:`~fiberrs.analysis.ResultLike`)."""
    needed = ("times", "positions", "obstacle_positions", "obstacle_radii", "v_perp")
    missing = [k for k in needed if not hasattr(res, k)]
    if missing:
        raise ConfigError(
            record(
                name,
                f"must be a fiberrs.Result (or result-like object); it has no {missing[0]}",
                type(res).__name__,
            )
        )


# ----------------------------------------------------------------------------------------------
# Per-result quantities (computed once, inside analysis.cached_contacts)
# ----------------------------------------------------------------------------------------------


def fiber_contacts(res: ResultLike) -> BoolArray:
    """Fiber-fiber contact flags ``(n_frames, n_fibers, n_fibers)``: ``[k, i, j]`` is ``True``
    when at frame ``k`` some bead of fiber ``i`` is closer than the repulsion cutoff
    ``R_c = cutoff_factor (a_i + a_j)`` (SPEC §3.1) to a bead of fiber ``j``; symmetric, ``False``
    on the diagonal.

    From the Rust core, ``res.system.fiber_contacts_frames(res.positions)`` (all frames at once,
    geometric: whether fiber-fiber repulsion is on does not matter), evaluated once per
    :func:`fiberrs.analysis.cached_contacts` block; for a one-fiber result all ``False``
    without a call. The returned array is shared inside such a block: do not modify it.
    """
    _check_result(res)
    r = analysis._all_positions(res)
    n = analysis.n_fibers(res)

    def compute() -> BoolArray:
        if n == 1:
            return np.zeros((r.shape[0], 1, 1), dtype=bool)
        flags = np.asarray(res.system.fiber_contacts_frames(r), dtype=bool)
        if flags.shape != (r.shape[0], n, n):
            raise ValueError(
                "res.system.fiber_contacts_frames: expected shape "
                f"{(r.shape[0], n, n)}, got {flags.shape}"
            )
        return flags

    return analysis._memo(res, "fiber_contacts", compute)


def _bead_radii(res: ResultLike) -> FloatArray:
    """Fiber bead radii ``(N_F,)``: ``res.fiber_radii``, else the system's, else
    ``res.fiber_radius`` for every bead."""
    n = int(np.asarray(res.positions).shape[1])
    raw = getattr(res, "fiber_radii", None)
    if raw is None:
        raw = getattr(res.system, "fiber_radii", None)
    if raw is not None:
        radii = np.asarray(raw, dtype=float).reshape(-1)
        if radii.shape == (n,):
            return radii
    return np.full(n, float(getattr(res, "fiber_radius", math.nan)))


def _array_bottom(res: ResultLike) -> float | None:
    """Height of the lowest obstacle bead bottom ``min(y_O - a_O)`` in ``L``, ``None`` without
    obstacles."""
    pos, rad = analysis._obstacles(res)
    if pos.shape[0] == 0:
        return None
    return float(np.min(pos[:, 1] - rad))


def _exit(t: FloatArray, xcm: FloatArray, bottom: float | None) -> tuple[bool, float, float, float]:
    """``(exited, t_exit, x_exit, y_exit)``: the first crossing of ``y_cm`` below ``bottom``,
    interpolated linearly between the two frames around it; the final frame (``exited`` false,
    ``t_exit`` the final time) if it never gets there or there is no array."""
    x, y = xcm[:, 0], xcm[:, 1]
    if bottom is None:
        return False, float(t[-1]), float(x[-1]), float(y[-1])
    below = np.flatnonzero(y < bottom)
    if below.size == 0:
        return False, float(t[-1]), float(x[-1]), float(y[-1])
    k = int(below[0])
    if k == 0:
        return True, float(t[0]), float(x[0]), float(y[0])
    s = (y[k - 1] - bottom) / (y[k - 1] - y[k])  # in [0, 1): y[k-1] >= bottom > y[k]
    return (
        True,
        float(t[k - 1] + s * (t[k] - t[k - 1])),
        float(x[k - 1] + s * (x[k] - x[k - 1])),
        bottom,
    )


def _pair_runs(contacts: BoolArray) -> Iterator[tuple[int, int, int, int]]:
    """``(i, j, first, last)`` of every run of contact frames of every pair ``i < j``, ordered by
    pair then time."""
    ever = contacts.any(axis=0)
    for i, j in zip(*np.nonzero(np.triu(ever, 1)), strict=True):
        for s, e in analysis._runs(contacts[:, i, j]):
            yield int(i), int(j), s, e


# ----------------------------------------------------------------------------------------------
# Tables
# ----------------------------------------------------------------------------------------------


def encounters(res: ResultLike) -> pd.DataFrame:
    """One row per fiber-fiber encounter: a run of consecutive frames in which fibers
    ``fiber_i < fiber_j`` are in contact (:func:`fiber_contacts`, the Rust core's pairs within
    ``R_c``), like :func:`fiberrs.analysis.contact_intervals` for obstacle contacts.

    Columns (:data:`ENCOUNTER_COLUMNS`): ``fiber_i``, ``fiber_j``; ``frame_start``,
    ``frame_end`` (inclusive frame indices); ``t_start``, ``t_end`` (their times, ``T``) and
    ``duration = t_end - t_start`` (``T``; 0 for a single-frame contact; an encounter still
    going on at the last frame ends there). Rows are ordered by pair, then time; no encounter
    gives an empty table with these columns.
    """
    pd = import_optional("pandas")

    _check_result(res)
    with analysis.cached_contacts(res):
        t = analysis._times(res)
        contacts = fiber_contacts(res)
    rows = [
        (i, j, s, e, float(t[s]), float(t[e]), float(t[e] - t[s]))
        for i, j, s, e in _pair_runs(contacts)
    ]
    df = pd.DataFrame(rows, columns=list(ENCOUNTER_COLUMNS))
    ints = dict.fromkeys(("fiber_i", "fiber_j", "frame_start", "frame_end"), "int64")
    floats = dict.fromkeys(("t_start", "t_end", "duration"), "float64")
    return df.astype({**ints, **floats})


def _nan(v: float | None) -> float:
    return math.nan if v is None else float(v)


def fiber_table(
    res: ResultLike,
    *,
    theta_tol: float = 2e-3,
    speed_tol: float = 1e-3,
    window: float = 5.0,
    min_free_time: float = 1.0,
    exit_y: float | None = None,
) -> pd.DataFrame:
    """One row per fiber of ``res`` (index ``0 .. n_fibers - 1``), columns :data:`FIBER_COLUMNS`.

    - ``fiber``, ``n_beads``; ``length = sum_i 2 a_i`` over its beads (``L = 2 a N_F``, SPEC
      A5), in ``L``;
    - ``outcome``: :func:`fiberrs.analysis.classify` with ``speed_tol`` (a fraction of
      ``V_perp``), ``window`` (``T``) and ``min_free_time`` (``T``);
    - ``delta_x = x_cm(t_exit) - x_cm(t_0)`` (``L``, signed): the net lateral displacement of the
      centre of mass from the first frame to where it leaves the obstacle array, i.e. the first
      time its ``y_cm`` is below ``exit_y`` (default: the lowest obstacle bead bottom
      ``min(y_O - a_O)``), linearly interpolated between the two frames around the crossing;
      ``exited`` says whether it got there and ``exit_time`` (``T``) is that time, ``NaN`` if
      not (then ``delta_x`` runs to the final frame). A fiber that starts below ``exit_y`` has
      exited at the first frame (``delta_x = 0``). Without obstacles (and no ``exit_y``) no
      fiber exits;
    - ``shift_delta_x``: :func:`fiberrs.analysis.lateral_shift`'s ``delta_x`` (``L``, with the
      tail; ``theta_tol`` in rad) after the last obstacle contact, ``0`` for a trapped fiber,
      ``NaN`` where it is not defined (never touched, or still in contact);
    - ``residence_time`` (first to last obstacle contact frame) and ``first_contact_time``, in
      ``T``, ``NaN`` without contact;
    - ``settling_speed = -(y_cm(t_1) - y_cm(t_0)) / (t_1 - t_0) / V_perp``: the mean vertical
      speed of the centre of mass over the fiber's own ``V_perp`` (column ``v_perp``, ``L/T``),
      with ``t_1`` the exit time, or the final time if the fiber has not exited (or exited at
      the first frame); ``NaN`` for a single frame;
    - ``n_encounters``: the fiber's encounters with other fibers (rows of :func:`encounters`
      with it as ``fiber_i`` or ``fiber_j``); ``encounter_time`` (``T``): the total time it is
      in contact with at least one other fiber (the durations ``t_last - t_first`` of the runs
      of such frames, overlapping encounters counted once).

    The obstacle and fiber-fiber contacts are each computed once for the whole table. Bad
    options raise :class:`~fiberrs.errors.ConfigError` naming the option and its range.
    """
    pd = import_optional("pandas")

    _check_result(res)
    opts = _options(theta_tol, speed_tol, window, min_free_time)
    ey = _exit_height(exit_y)
    rows: list[dict[str, Any]] = []
    with analysis.cached_contacts(res):
        t = analysis._times(res)
        offsets = analysis._offsets(res)
        radii = _bead_radii(res)
        bottom = _array_bottom(res) if ey is None else ey
        contacts = fiber_contacts(res)
        pair_count = np.zeros(len(offsets) - 1, dtype=np.int64)
        for i, j, _, _ in _pair_runs(contacts):
            pair_count[i] += 1
            pair_count[j] += 1
        for k in range(len(offsets) - 1):
            outcome = analysis.classify(
                res,
                fiber=k,
                speed_tol=opts["speed_tol"],
                window=opts["window"],
                min_free_time=opts["min_free_time"],
            )
            xcm = analysis.center_of_mass(res, k)
            exited, t_exit, x_exit, y_exit = _exit(t, xcm, bottom)
            try:
                shift = analysis.lateral_shift(res, theta_tol=opts["theta_tol"], fiber=k).delta_x
            except ValueError:
                shift = 0.0 if outcome == "trapped" else math.nan
            v_perp = analysis.fiber_v_perp(res, k)
            t1, y1 = (t_exit, y_exit) if exited and t_exit > t[0] else (t[-1], xcm[-1, 1])
            settling = -(y1 - xcm[0, 1]) / (t1 - t[0]) / v_perp if t1 > t[0] else math.nan
            met = np.asarray(contacts[:, k, :].any(axis=1), dtype=bool)
            rows.append(
                {
                    "fiber": k,
                    "n_beads": offsets[k + 1] - offsets[k],
                    "length": float(2.0 * np.sum(radii[offsets[k] : offsets[k + 1]])),
                    "outcome": outcome,
                    "delta_x": float(x_exit - xcm[0, 0]),
                    "exited": bool(exited),
                    "exit_time": t_exit if exited else math.nan,
                    "shift_delta_x": float(shift),
                    "residence_time": _nan(analysis.residence_time(res, k)),
                    "first_contact_time": _nan(analysis.first_contact_time(res, k)),
                    "settling_speed": float(settling),
                    "v_perp": float(v_perp),
                    "n_encounters": int(pair_count[k]),
                    "encounter_time": float(sum(t[e] - t[s] for s, e in analysis._runs(met))),
                }
            )
    df = pd.DataFrame(rows, columns=list(FIBER_COLUMNS))
    df["outcome"] = df["outcome"].astype(object)
    return df.astype({"exited": bool, "n_beads": "int64", "n_encounters": "int64"})


# ----------------------------------------------------------------------------------------------
# Summary
# ----------------------------------------------------------------------------------------------


def _stats(values: Any, suffix: str = "") -> dict[str, float | int | None]:
    """``n``, ``mean``, ``var`` (sample variance, ``ddof = 1``), ``std = sqrt(var)``,
    ``sem = std / sqrt(n)`` and the mean of ``|values|`` over the finite ``values``, keys
    ``n_delta_x<suffix>`` and ``delta_x_<stat><suffix>``."""
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    n = int(v.size)
    var = float(np.var(v, ddof=1)) if n >= 2 else None
    std = math.sqrt(var) if var is not None else None
    return {
        f"n_delta_x{suffix}": n,
        f"delta_x_mean{suffix}": float(np.mean(v)) if n else None,
        f"delta_x_var{suffix}": var,
        f"delta_x_std{suffix}": std,
        f"delta_x_sem{suffix}": std / math.sqrt(n) if std is not None else None,
        f"delta_x_abs_mean{suffix}": float(np.mean(np.abs(v))) if n else None,
    }


def _single_speed(single: Any, options: dict[str, Any]) -> float:
    """The settling speed ratio ``V / V_perp`` of a single fiber: ``single`` itself (a number),
    or :func:`fiber_table`'s ``settling_speed`` of a one-fiber result."""
    if isinstance(single, (int, float, np.integer, np.floating)) and not isinstance(single, bool):
        return _positive("single", single, " (a settling speed ratio V / V_perp)")
    if not hasattr(single, "positions"):
        raise ConfigError(
            record(
                "single",
                "must be a one-fiber fiberrs.Result or its settling speed ratio (a number > 0)",
                type(single).__name__,
            )
        )
    _check_result(single, "single")
    n = analysis.n_fibers(single)
    if n != 1:
        raise ConfigError(record("single", f"must be a one-fiber result, got {n} fibers", n))
    value = float(fiber_table(single, **options)["settling_speed"].iloc[0])
    if not math.isfinite(value) or value <= 0.0:
        raise ConfigError(
            record("single", "its settling speed must be a number > 0 (it has one frame?)", value)
        )
    return value


def suspension_summary(
    res: ResultLike,
    single: ResultLike | float | None = None,
    *,
    theta_tol: float = 2e-3,
    speed_tol: float = 1e-3,
    window: float = 5.0,
    min_free_time: float = 1.0,
    exit_y: float | None = None,
    table: pd.DataFrame | None = None,
) -> dict[str, Any]:
    """JSON-serialisable statistics of a suspension run (floats, ints; ``None`` where
    undefined), from its :func:`fiber_table` (``table``, if already computed with the same
    options) and :func:`encounters`; the options as for :func:`fiber_table`.

    - ``n_fibers``, ``n_frames``, ``t_final`` (the time of the last frame, ``T``);
    - per outcome ``o`` of :data:`OUTCOMES`: ``n_<o>`` and ``fraction_<o> = n_<o> / n_fibers``;
      ``n_decided = n_fibers - n_undecided``; ``trapping_fraction = n_trapped / n_decided``:
      the denominator is every fiber whose outcome is decided (glided, trapped or no_contact;
      ``None`` if none is); ``trapping_fraction_of_contacts = n_trapped / (n_trapped +
      n_glided)``: only the decided fibers that touched an obstacle;
    - ``n_exited`` and ``fraction_exited = n_exited / n_fibers``; the lateral displacement
      ``delta_x`` (``L``) over the fibers that exited: ``n_delta_x``, ``delta_x_mean``,
      ``delta_x_var`` (sample variance ``sum (d - mean)^2 / (n - 1)``, ``L^2``; it needs two
      fibers), ``delta_x_std = sqrt(var)``, ``delta_x_sem = std / sqrt(n)`` (standard error of
      the mean), ``delta_x_abs_mean = mean |delta_x|``; the same over all fibers with the suffix
      ``_all`` (``n_delta_x_all``, ``delta_x_mean_all``, ...);
    - ``settling_speed_mean`` and ``settling_speed_std`` (``ddof = 1``) of the fibers'
      ``settling_speed`` (``V / V_perp``, each fiber's own ``V_perp``); with ``single`` (a
      one-fiber :class:`~fiberrs.Result` of the same fiber alone, analysed the same way, or its
      settling speed ratio as a number > 0) also ``single_settling_speed`` and
      ``settling_speed_ratio_to_single = settling_speed_mean / single_settling_speed``
      (> 1: the suspension settles faster than the fiber alone); ``None`` without ``single``;
    - encounters: ``n_encounters`` (rows of :func:`encounters`), ``encounter_duration_mean``
      and ``encounter_duration_max`` (``T``; ``None`` without encounters),
      ``encounter_time_mean`` (the fibers' mean ``encounter_time``, ``T``) and
      ``fraction_met``: the fraction of fibers with at least one encounter.
    """
    _check_result(res)
    options: dict[str, Any] = {
        **_options(theta_tol, speed_tol, window, min_free_time),
        "exit_y": _exit_height(exit_y),
    }
    single_speed = None if single is None else _single_speed(single, options)
    with analysis.cached_contacts(res):
        t = analysis._times(res)
        tab = fiber_table(res, **options) if table is None else table
        enc = encounters(res)
    n = analysis.n_fibers(res)
    if not hasattr(tab, "columns") or len(tab) != n or "outcome" not in tab.columns:
        raise ConfigError(
            record("table", f"must be the fiber_table of res, one row per fiber ({n})", len(tab))
        )
    out: dict[str, Any] = {"n_fibers": n, "n_frames": int(t.size), "t_final": float(t[-1])}
    outcome = tab["outcome"].to_numpy(dtype=object)
    counts = {o: int(np.sum(outcome == o)) for o in OUTCOMES}
    for o in OUTCOMES:
        out[f"n_{o}"] = counts[o]
    for o in OUTCOMES:
        out[f"fraction_{o}"] = counts[o] / n
    decided = n - counts["undecided"]
    touched = counts["trapped"] + counts["glided"]
    out["n_decided"] = decided
    out["trapping_fraction"] = counts["trapped"] / decided if decided else None
    out["trapping_fraction_of_contacts"] = counts["trapped"] / touched if touched else None
    exited = tab["exited"].to_numpy(dtype=bool)
    dx = tab["delta_x"].to_numpy(dtype=float)
    out["n_exited"] = int(exited.sum())
    out["fraction_exited"] = float(exited.mean())
    out.update(_stats(dx[exited]))
    out.update(_stats(dx, "_all"))
    speed = tab["settling_speed"].to_numpy(dtype=float)
    speed = speed[np.isfinite(speed)]
    mean_speed = float(np.mean(speed)) if speed.size else None
    out["settling_speed_mean"] = mean_speed
    out["settling_speed_std"] = float(np.std(speed, ddof=1)) if speed.size >= 2 else None
    out["single_settling_speed"] = single_speed
    out["settling_speed_ratio_to_single"] = (
        None if single_speed is None or mean_speed is None else mean_speed / single_speed
    )
    durations = enc["duration"].to_numpy(dtype=float)
    out["n_encounters"] = int(len(enc))
    out["encounter_duration_mean"] = float(np.mean(durations)) if durations.size else None
    out["encounter_duration_max"] = float(np.max(durations)) if durations.size else None
    out["encounter_time_mean"] = float(np.mean(tab["encounter_time"].to_numpy(dtype=float)))
    out["fraction_met"] = float(np.mean(tab["n_encounters"].to_numpy() > 0))
    return {k: analysis._clean(v) for k, v in out.items()}


# ----------------------------------------------------------------------------------------------
# Sweeps
# ----------------------------------------------------------------------------------------------


def _sweep_table(sweep_result: Any) -> pd.DataFrame:
    table = getattr(sweep_result, "table", None)
    if (
        table is None
        or not hasattr(table, "columns")
        or "run_id" not in table.columns
        or not callable(getattr(sweep_result, "load", None))
    ):
        raise ConfigError(
            record(
                "sweep_result",
                "must be a fiberrs.SweepResult (a .table with run_id and .load(run_id))",
                type(sweep_result).__name__,
            )
        )
    return table


def _input_columns(table: pd.DataFrame) -> list[str]:
    """The run's input columns of a sweep table: those between ``run_id`` and ``status`` (the
    order :mod:`fiberrs.sweep` writes), or all but ``run_id`` without a ``status`` column."""
    cols = [str(c) for c in table.columns]
    stop = cols.index("status") if "status" in cols else len(cols)
    return [c for c in cols[:stop] if c != "run_id"]


def _load(sweep_result: Any, run_id: str) -> Any:
    """The run's result, ``None`` when it has no run file (pending, or failed before its first
    frame) or no frame."""
    run_file = getattr(sweep_result, "run_file", None)
    if callable(run_file):
        if not run_file(run_id).exists():
            return None
    res = sweep_result.load(run_id)
    if res is None or np.asarray(res.times).size == 0:
        return None
    return res


def _runs_of(sweep_result: Any) -> Iterator[tuple[dict[str, Any], Any]]:
    """``(row, result or None)`` per run of the sweep, loading one result at a time."""
    table = _sweep_table(sweep_result)
    for _, row in table.iterrows():
        yield dict(row), _load(sweep_result, str(row["run_id"]))


def sweep_table(
    sweep_result: Any,
    single: ResultLike | float | None = None,
    **options: Any,
) -> pd.DataFrame:
    """One row per run of a :class:`~fiberrs.sweep.SweepResult`, in its table's order:
    ``run_id``, the run's input columns (those of ``sweep_result.table`` before ``status``, e.g.
    a ``label`` or the swept parameters), its ``status`` and its :func:`suspension_summary`
    (with ``single`` and the keyword ``options`` of :func:`fiber_table`, the same for every
    run); where a summary key is also an input column (``n_fibers`` of
    :func:`fiberrs.sweep.run_cases`) the input is kept. A run without a run file (pending, or
    failed before its first frame) has missing (``NaN``) summary columns. Results are loaded
    one at a time, so a sweep of large runs is never held in memory at once.
    """
    pd = import_optional("pandas")

    table = _sweep_table(sweep_result)
    inputs = _input_columns(table)
    rows = []
    for row, res in _runs_of(sweep_result):
        out = {"run_id": row["run_id"], **{c: row[c] for c in inputs}}
        out["status"] = row.get("status")
        if res is not None:
            summ = suspension_summary(res, single, **options)
            out.update({k: v for k, v in summ.items() if k not in out})
        rows.append(out)
    return pd.DataFrame(rows)


def fiber_rows(sweep_result: Any, *, inputs: bool = False, **options: Any) -> pd.DataFrame:
    """The :func:`fiber_table` of every run of a :class:`~fiberrs.sweep.SweepResult`,
    concatenated in table order, with a first ``run_id`` column (and, with ``inputs=True``, the
    run's input columns after it, as in :func:`sweep_table`); ``options`` as for
    :func:`fiber_table`. Runs without a run file contribute no row. Join with
    :func:`sweep_table` on ``run_id``.
    """
    pd = import_optional("pandas")

    table = _sweep_table(sweep_result)
    cols = _input_columns(table) if inputs else []
    parts = []
    for row, res in _runs_of(sweep_result):
        if res is None:
            continue
        tab = fiber_table(res, **options)
        front = {"run_id": row["run_id"], **{c: row[c] for c in cols}}
        for i, (k, v) in enumerate(front.items()):
            tab.insert(i, k, [v] * len(tab))
        parts.append(tab)
    if not parts:
        return pd.DataFrame(columns=["run_id", *cols, *FIBER_COLUMNS])
    return pd.concat(parts, ignore_index=True)

"""Tables of sweep results (one row per run, :attr:`fiberrs.sweep.SweepResult.table`): the run
table of a result, a DataFrame or a Dataset; rows selected by column values; a column as
numbers; the trapping counts per cell of Fig. 6 (:func:`trapping_counts`). pandas is the
``sweep`` extra (:mod:`fiberrs._dependencies`)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np

from .._dependencies import import_optional

if TYPE_CHECKING:
    import pandas as pd

__all__ = ["as_table", "numeric_column", "select_rows", "trapping_counts"]


def as_table(data: Any) -> pd.DataFrame:
    """The run table of ``data``: a :class:`SweepResult`, a DataFrame (returned as is) or an
    ``xarray.Dataset`` (flattened back to one row per grid point)."""
    pd = import_optional("pandas")

    if isinstance(getattr(data, "table", None), pd.DataFrame):  # a SweepResult
        return data.table
    if isinstance(data, pd.DataFrame):
        return data
    if hasattr(data, "to_dataframe"):  # xarray.Dataset
        return data.to_dataframe().reset_index()
    raise TypeError(f"expected a SweepResult, DataFrame or xarray.Dataset, got {type(data)}")


def select_rows(df: pd.DataFrame, where: Mapping[str, Any] | None) -> pd.DataFrame:
    """The rows of ``df`` whose columns equal ``where``'s values (numbers compared with a
    relative tolerance of 1e-9, so 0.3 matches a grid value 0.30000000000000004)."""
    if not where:
        return df
    mask = np.ones(len(df), dtype=bool)
    for key, value in where.items():
        if key not in df:
            raise KeyError(f"where: no column {key!r}")
        col = df[key]
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            mask &= np.isclose(numeric_column(col), float(value), rtol=1e-9, atol=1e-12)
        else:
            mask &= (col == value).to_numpy()
    return df[mask]


def numeric_column(col: Any) -> np.ndarray:
    """A column as a float array (non-numbers as NaN)."""
    pd = import_optional("pandas")

    return pd.to_numeric(col, errors="coerce").to_numpy(dtype=float)


def trapping_counts(data: Any, x: str = "K", y: str = "Be", *, where: Any = None) -> pd.DataFrame:
    """Trapping events per ``(x, y)`` cell over every other parameter (e.g. the offsets
    ``D_x/L``): columns ``x, y, n_runs`` (completed runs), ``n_trapped`` (TE) and
    ``trapping_probability`` (``n_trapped / n_runs``)."""
    df = select_rows(as_table(data), where)
    df = df[df["status"] == "completed"].assign(_trapped=lambda d: d["outcome"] == "trapped")
    g = df.groupby([x, y], sort=True)["_trapped"]
    out = g.agg(n_runs="size", n_trapped="sum").reset_index()
    out["n_trapped"] = out["n_trapped"].astype(int)
    out["trapping_probability"] = out["n_trapped"] / out["n_runs"]
    return out

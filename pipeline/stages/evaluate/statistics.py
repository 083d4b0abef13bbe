"""The evaluation's summary tables, computed from the result rows: medians by task, class and joint, ratios, tests.

Every function takes the rows of ``results.parquet`` as a :class:`pandas.DataFrame`
(:data:`pipeline.core.artifacts.evaluate.RESULTS_SCHEMA`) and uses only the rows with
``status == "ok"``; the ``human`` rows (the segments' own figures) are left out. A method is
named by its :func:`label`: ``fpca_map (per_task)`` for a learned method, the bare name otherwise,
and ``fpca_map_personal k=2 (per_task)`` for a row with ``personal_k``.

* :func:`median_table`: the median of a figure per method and per value of a column (task,
  task class), with the trial count;
* :func:`per_joint_table`: the median per-joint RMSE (deg) per method;
* :func:`ratio_table`: each method's median joint RMSE over that of ``human_repeat``,
  ``min_jerk`` and ``promp`` (of the same grouping);
* :func:`paired_tests`: per pair of methods, the two-sided Wilcoxon signed-rank test
  (:func:`scipy.stats.wilcoxon`) of their joint RMSE on the trials both scored, with the median
  of the paired differences (first minus second: negative means the first came closer).
"""

from __future__ import annotations

from collections.abc import Sequence
from itertools import combinations

import numpy as np
import pandas as pd
from scipy.stats import wilcoxon

from pipeline.config.evaluate import HUMAN
from pipeline.core.vocabulary.columns import JOINT_COLUMNS

#: A trial's identity in the result rows.
TRIAL = ["subject", "task", "rep"]


def label(method: str, basis: str, personal_k: object = None) -> str:
    """``fpca_map (per_task)`` for a learned method, the bare name otherwise; ``personal_k`` (null or
    NaN for none) adds ``k=2``: ``fpca_map_personal k=2 (per_task)``."""
    if personal_k is not None and not pd.isna(personal_k):
        method = f"{method} k={int(personal_k)}"  # type: ignore[call-overload]
    return f"{method} ({basis})" if basis else method


def row_labels(df: pd.DataFrame) -> list[str]:
    """:func:`label` of every row (results without a ``personal_k`` column, older ones, read as null)."""
    ks = (pd.to_numeric(df["personal_k"]).to_numpy(dtype=float, na_value=np.nan) if "personal_k" in df.columns
          else np.full(len(df), np.nan))
    ks = np.where(np.isnan(ks), -1, ks).astype(int)
    made: dict[tuple[str, str, int], str] = {}  # a few distinct labels over many rows
    out = []
    for key in zip(df["method"].to_numpy(dtype=object), df["basis"].to_numpy(dtype=object), ks.tolist(), strict=True):
        if key not in made:
            made[key] = label(key[0], key[1], None if key[2] < 0 else key[2])
        out.append(made[key])
    return out


def scored(df: pd.DataFrame) -> pd.DataFrame:
    """The rows with a motion (``status == "ok"``), less the ``human`` rows, with a ``label`` column."""
    ok = df[(df.method != HUMAN) & (df.status == "ok")].copy()
    ok["label"] = row_labels(ok)
    return ok


def labels(df: pd.DataFrame) -> list[str]:
    """The methods' labels in the order the rows list them."""
    return list(dict.fromkeys(scored(df).label))


def median_table(df: pd.DataFrame, by: str, metric: str = "joint_rmse_deg") -> pd.DataFrame:
    """Median of ``metric`` per method (rows, in :func:`labels` order) and value of ``by`` (columns, sorted).

    Returns a frame of medians (NaN where a method has no trial of that value); its attribute
    ``attrs["n"]`` holds the matching trial counts.
    """
    ok = scored(df).dropna(subset=[metric])
    med = ok.pivot_table(index="label", columns=by, values=metric, aggfunc="median")
    n = ok.pivot_table(index="label", columns=by, values=metric, aggfunc="size")
    order = [x for x in labels(df) if x in med.index]
    med, n = med.reindex(order), n.reindex(order).fillna(0).astype(int)
    med.attrs["n"] = n
    return med


def per_joint_table(df: pd.DataFrame) -> pd.DataFrame:
    """Median per-joint RMSE (deg) per method: rows in :func:`labels` order, columns q1..q7."""
    ok = scored(df)
    cols = [f"joint_rmse_{q}_deg" for q in JOINT_COLUMNS]
    table = ok.groupby("label", sort=False)[cols].median()
    table.columns = list(JOINT_COLUMNS)
    return table.reindex([x for x in labels(df) if x in table.index])


def ratio_table(df: pd.DataFrame, references: Sequence[str] = ("human_repeat", "min_jerk", "promp")) -> pd.DataFrame:
    """Per method: trials, median joint RMSE (deg), and its ratio to each of ``references``.

    A learned reference (``promp``) is taken in the method's own grouping (``fpca_map (global)``
    against ``promp (global)``); for a method without a grouping, ``per_task``. A ratio below 1:
    the method came closer than the reference. Columns ``trials``, ``median_deg`` and
    ``over_<reference>``; NaN where the reference did not run.
    """
    ok = scored(df)
    med = ok.groupby("label", sort=False).joint_rmse_deg.median()
    count = ok.groupby("label", sort=False).size()
    basis_of = dict(zip(ok.label, ok.basis, strict=True))
    learned = set(ok[ok.basis != ""].method)
    rows = []
    for name in labels(df):
        row = {"label": name, "trials": int(count[name]), "median_deg": float(med[name])}
        for ref in references:
            ref_label = label(ref, basis_of[name] or "per_task") if ref in learned else ref
            den = med.get(ref_label, np.nan)
            row[f"over_{ref}"] = float(med[name] / den) if np.isfinite(den) and den > 0 else np.nan
        rows.append(row)
    return pd.DataFrame(rows).set_index("label")


def paired_tests(df: pd.DataFrame, metric: str = "joint_rmse_deg") -> pd.DataFrame:
    """Two-sided Wilcoxon signed-rank test of ``metric`` for every pair of methods (module docstring).

    Returns one row per pair ``(a, b)`` with ``a`` listed before ``b`` in :func:`labels`: ``n_pairs``
    (trials both scored), ``median_a``, ``median_b`` (over those trials), ``median_difference``
    (median of ``a - b`` over them), ``statistic`` and ``p_value`` of :func:`scipy.stats.wilcoxon`
    on the pairs (NaN for fewer than two pairs or when every difference is zero).
    """
    ok = scored(df).dropna(subset=[metric])
    wide = ok.pivot_table(index=TRIAL, columns="label", values=metric, aggfunc="first")
    rows = []
    for a, b in combinations([x for x in labels(df) if x in wide.columns], 2):
        pair = wide[[a, b]].dropna()
        x, y = pair[a].to_numpy(float), pair[b].to_numpy(float)
        d = x - y
        stat = p = np.nan
        if d.size >= 2 and np.any(d != 0):
            res = wilcoxon(x, y)
            stat, p = float(res.statistic), float(res.pvalue)
        rows.append({"a": a, "b": b, "n_pairs": int(d.size), "median_a": float(np.median(x)) if d.size else np.nan,
                     "median_b": float(np.median(y)) if d.size else np.nan,
                     "median_difference": float(np.median(d)) if d.size else np.nan, "statistic": stat,
                     "p_value": p})
    return pd.DataFrame(rows, columns=["a", "b", "n_pairs", "median_a", "median_b", "median_difference",
                                       "statistic", "p_value"])

"""Comparison of model tables: RMSE and max abs error per quantity group (docs/columns.md)."""

from __future__ import annotations

import numpy as np

from tripteron_rps.columns import COLUMNS, column_groups

from .gates import tier_of

RESULT_COLUMNS = ["mechanism", "trajectory", "model_a", "model_b", "quantity", "n_samples",
                  "rmse", "max_abs", "tol", "passed"]

BASE_PAIRS = [("analytic", "pinocchio"), ("analytic", "mujoco"), ("pinocchio", "mujoco")]
ORIGINAL_PAIRS = [("analytic", "pinocchio-original"), ("analytic", "mujoco-original"),
                  ("pinocchio-original", "mujoco-original")]


def model_pairs(mechanism):
    """Model pairs compared for a mechanism, in report order."""
    return BASE_PAIRS + (ORIGINAL_PAIRS if mechanism == "tripteron" else [])


def models_of(mechanism):
    """Every model run for a mechanism: (name, model, variant)."""
    models = [("analytic", "analytic", "modified"), ("pinocchio", "pinocchio", "modified"),
              ("mujoco", "mujoco", "modified")]
    if mechanism == "tripteron":
        models += [("pinocchio-original", "pinocchio", "original"),
                   ("mujoco-original", "mujoco", "original")]
    return models


class Running:
    """RMSE and max abs error of an error array given in chunks of samples (running sums).

    ``add`` each chunk (any shape, first axis samples); the figures are those of the whole
    array: RMSE = sqrt(sum of squares / number of entries), max abs over every chunk.
    """

    def __init__(self):
        self.n, self.size, self.sumsq, self.max_abs = 0, 0, 0.0, 0.0

    def add(self, diff):
        """Add one chunk of the error array; returns self."""
        diff = np.asarray(diff, dtype=float)
        self.n += diff.shape[0]
        if diff.size:
            self.size += diff.size
            self.sumsq += float(np.sum(diff**2))
            self.max_abs = max(self.max_abs, float(np.max(np.abs(diff))))
        return self

    @property
    def rmse(self):
        """RMS of every entry added (0 when none)."""
        return float(np.sqrt(self.sumsq / self.size)) if self.size else 0.0


def error_row(mechanism, trajectory, model_a, model_b, quantity, diff, tiers):
    """One results row from an error array (any shape, first axis samples) or a `Running`."""
    stats = diff if isinstance(diff, Running) else Running().add(diff)
    n, rmse, max_abs = stats.n, stats.rmse, stats.max_abs
    tier = tier_of(model_a, model_b, quantity, mechanism)
    tol = None if tier is None else tiers[tier].rmse
    passed = True if tier is None else tiers[tier].passes(rmse, max_abs)
    return {"mechanism": mechanism, "trajectory": trajectory, "model_a": model_a,
            "model_b": model_b, "quantity": quantity, "n_samples": n, "rmse": rmse,
            "max_abs": max_abs, "tol": tol, "passed": passed}


def compare_tables(mechanism, trajectory, tables, tiers):
    """Rows comparing every model pair, quantity group by quantity group.

    Args:
        mechanism: ``tripteron`` or ``rps``.
        trajectory: the trajectory's stem.
        tables: model name -> array (N, len(COLUMNS[mechanism])).
        tiers: from `gates.load_tiers`.

    Returns:
        list of row dicts (RESULT_COLUMNS).
    """
    index = {c: i for i, c in enumerate(COLUMNS[mechanism])}
    rows = []
    for a, b in model_pairs(mechanism):
        for quantity, cols in column_groups(mechanism).items():
            idx = [index[c] for c in cols]
            diff = tables[a][:, idx] - tables[b][:, idx]
            if quantity == "pose":
                # q and -q are the same rotation; the tables use e0 >= 0, and where e0 = 0 the
                # sign is arbitrary: compare the closer of the two
                qa, qb = tables[a][:, idx[3:]], tables[b][:, idx[3:]]
                flip = np.sum((qa + qb) ** 2, axis=1) < np.sum((qa - qb) ** 2, axis=1)
                diff[flip, 3:] = qa[flip] + qb[flip]
            rows.append(error_row(mechanism, trajectory, a, b, quantity, diff, tiers))
    return rows


def pairs_of(mechanism, names):
    """Model pairs compared among `names` (built-in first, then the researcher's), in order.

    The built-in pairs keep section 8's order; each further model is then paired with every
    model before it, as (that model, earlier model).
    """
    builtin = [p for p in model_pairs(mechanism) if p[0] in names and p[1] in names]
    known = {m for p in model_pairs(mechanism) for m in p}
    pairs = list(builtin)
    for i, b in enumerate(names):
        if b in known:
            continue
        pairs += [(b, a) for a in names[:i]]
    return pairs


def relative_tolerance(a, b, factor=1e-10):
    """Section-9 gate: factor x max(1, max |x| over the group in both tables)."""
    scale = max(1.0, float(np.max(np.abs(a), initial=0.0)), float(np.max(np.abs(b), initial=0.0)))
    return factor * scale


def compare_partial(mechanism, trajectory, tables, provided, pairs, tiers, **kwargs):
    """Rows comparing model pairs on the columns both provide, quantity group by group.

    Args:
        mechanism: the mechanism's name.
        trajectory: the trajectory's stem.
        tables: model name -> array (N, len(columns)), NaN in columns a model left out.
        provided: model name -> the columns it provides (None: all of them).
        pairs: (model_a, model_b) in report order (`pairs_of`).
        tiers: from `gates.load_tiers`.
        kwargs: ``columns``, ``groups``, ``relative``, ``indeterminate`` (`Comparison`).

    Returns:
        list of row dicts (RESULT_COLUMNS); a group neither model of a pair provides gives no row.
    """
    comparison = Comparison(mechanism, trajectory, provided, pairs, **kwargs)
    comparison.add(tables)
    return comparison.rows(tiers)


class Comparison:
    """`compare_partial` over tables given in chunks of samples (running sums per row).

    Args:
        mechanism: the mechanism's name.
        trajectory: the trajectory's stem.
        provided: model name -> the columns it provides (None: all of them).
        pairs: (model_a, model_b) in report order (`pairs_of`).
        tiers: from `gates.load_tiers`.
        columns: the output columns (default: the built-in mechanism's).
        groups: quantity -> columns (default: `column_groups(mechanism)`).
        relative: None for the built-in tiers, or the factor of the relative gate (section-9
            mechanisms: `relative_tolerance`).
        indeterminate: columns that move along redundant closure rows: a group's figures are
            over its other columns (gated), or over all of them, ungated, when every column of
            the group is indeterminate.

    """

    def __init__(self, mechanism, trajectory, provided, pairs, *, columns=None, groups=None,
                 relative=None, indeterminate=frozenset()):
        self.mechanism, self.trajectory, self.relative = mechanism, trajectory, relative
        columns = COLUMNS[mechanism] if columns is None else columns
        groups = column_groups(mechanism) if groups is None else groups
        index = {c: i for i, c in enumerate(columns)}
        self.items = []  # (a, b, quantity, column indices, whole pose group, gated)
        for a, b in pairs:
            have = set(columns) if provided is None else (
                set(provided.get(a, columns)) & set(provided.get(b, columns)))
            for quantity, cols in groups.items():
                idx = [index[c] for c in cols if c in have]
                if not idx:
                    continue
                idx = [i for i in idx if columns[i] not in indeterminate] or idx
                gated = all(columns[i] not in indeterminate for i in idx)
                self.items.append((a, b, quantity, idx,
                                   quantity == "pose" and len(idx) == len(cols), gated))
        self.stats = [Running() for _ in self.items]
        self.scale = [1.0] * len(self.items)  # relative gate: max(1, max |x|) so far

    def add(self, tables):
        """Add one chunk: model name -> array (n, len(columns)) of the same samples."""
        for k, (a, b, _quantity, idx, pose, _gated) in enumerate(self.items):
            xa, xb = tables[a][:, idx], tables[b][:, idx]
            diff = xa - xb
            if pose:
                # q and -q are the same rotation; the tables use e0 >= 0, and where e0 = 0
                # the sign is arbitrary: compare the closer of the two
                qa, qb = xa[:, 3:], xb[:, 3:]
                flip = np.sum((qa + qb) ** 2, axis=1) < np.sum((qa - qb) ** 2, axis=1)
                diff[flip, 3:] = qa[flip] + qb[flip]
            self.stats[k].add(diff)
            if self.relative is not None:
                self.scale[k] = max(self.scale[k], relative_tolerance(xa, xb, 1.0))

    def rows(self, tiers):
        """The rows (RESULT_COLUMNS) of everything added."""
        rows = []
        for (a, b, quantity, _idx, _pose, gated), stats, scale in zip(
                self.items, self.stats, self.scale, strict=True):
            row = error_row(self.mechanism, self.trajectory, a, b, quantity, stats, tiers)
            if self.relative is not None:
                tol = self.relative * scale if gated else None
                row["tol"] = tol
                row["passed"] = True if tol is None else bool(
                    row["rmse"] <= tol and row["max_abs"] <= tol)
            rows.append(row)
        return rows

"""The thesis's reported numbers (Chapter VI), transcribed from its tables, so that a
results table can be printed beside them. Each row: the parameters that identify it (paths
as in a sweep config), average time to completion, best performance, the optimal distance
printed beside it, and the number of episodes to reach the best."""

from __future__ import annotations

_TABLE_6_1 = [
    (0.1, 0.9, 0.9, 140.5, 37, 27, 238), (0.3, 0.9, 0.9, 101.6, 34, 27, 327),
    (0.5, 0.9, 0.9, 96.6, 34, 27, 68), (0.7, 0.9, 0.9, 73.5, 28, 27, 156),
    (0.9, 0.9, 0.9, 77.2, 30, 27, 99), (0.7, 0.1, 0.9, 97.3, 33, 30, 134),
    (0.7, 0.3, 0.9, 81.3, 35, 30, 100), (0.7, 0.5, 0.9, 69.5, 33, 30, 209),
    (0.7, 0.7, 0.9, 71.8, 39, 30, 86), (0.7, 0.9, 0.9, 73.6, 39, 30, 132),
    (0.7, 0.5, 0.1, 128.9, 29, 29, 190), (0.7, 0.5, 0.3, 89.5, 29, 29, 154),
    (0.7, 0.5, 0.5, 68.9, 29, 29, 94), (0.7, 0.5, 0.7, 51.8, 29, 29, 45),
    (0.7, 0.5, 0.9, 49.9, 29, 29, 66)]
_TABLE_6_2 = [
    (0.90, 140.5, 1932, 31, 194), (0.92, 101.6, 1467, 31, 198), (0.94, 96.6, 873, 31, 193),
    (0.96, 73.5, 287, 31, 189), (0.98, 77.2, 77, 31, 120), (1.00, 51.3, 31, 31, 72)]
_TABLE_6_3 = [
    (0.1, 0.9, 81.9, 52, 31, 35), (0.3, 0.9, 68.3, 44, 31, 41), (0.5, 0.9, 73.4, 48, 31, 37),
    (0.7, 0.9, 80.7, 54, 31, 43), (0.9, 0.9, 94.6, 65, 31, 51), (0.3, 0.1, 99.5, 57, 29, 39),
    (0.3, 0.3, 93.9, 53, 29, 43), (0.3, 0.5, 77.9, 48, 29, 45), (0.3, 0.7, 72.3, 45, 29, 38),
    (0.3, 0.9, 67.9, 42, 29, 40)]


def _rows(table, keys):
    n = len(keys)
    return [dict(zip(keys, row[:n]), average_time=row[n], best_performance=row[n + 1],
                 optimal_distance=row[n + 2], episodes_to_best=row[n + 3]) for row in table]


TABLES = {
    "Table 6.1": _rows(_TABLE_6_1, ("alpha", "lam", "gamma")),
    "Table 6.2": _rows(_TABLE_6_2, ("mu",)),
    "Table 6.3": _rows(_TABLE_6_3, ("high.alpha", "low.alpha")),
}
"""Rows of Tables 6.1–6.3. Table 6.2's average-time column repeats Table 6.1's first five
rows (140.5 … 77.2), a defect of the thesis: those numbers are not Table 6.2's."""


def beside(table: str, parameters: list) -> list[dict | None]:
    """The row of ``table`` for each point, given each point's ``parameters(path)``
    (a function giving the agent's value of a path such as "alpha" or "high.alpha").
    When there are as many points as rows, row i goes with point i if their parameters
    agree (Table 6.1 repeats a row across groups); otherwise the first row that agrees."""
    rows = TABLES[table]
    keys = [k for k in rows[0] if k not in _MEASURES]
    agree = lambda row, get: all(abs(float(get(k)) - row[k]) < 1e-9 for k in keys)
    if len(parameters) == len(rows):
        return [row if agree(row, get) else None for row, get in zip(rows, parameters)]
    return [next((row for row in rows if agree(row, get)), None) for get in parameters]


_MEASURES = ("average_time", "best_performance", "optimal_distance", "episodes_to_best")

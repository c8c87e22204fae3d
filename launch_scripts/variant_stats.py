#!/usr/bin/env python3
"""The numbers issue 37's variant tables give, from each run's CSV (a trainer's metrics.csv,
a learner's eval.csv, or the card's per-seed CSV): the first evaluation at 90% of the expert,
the evaluations below half the expert after it, the longest such run, the mean of the last 5
over the expert, and the mean C-validity of the last 5.

    launch_scripts/variant_stats.py --expert 4317.9 --until 300000 LABEL=CSV [LABEL=CSV ...]

Prints a markdown table, a column per run. Standard library only.
"""

from __future__ import annotations

import argparse
import csv
import math


def rows_of(path: str, until: float) -> list[tuple[float, float, float]]:
    out = []
    with open(path) as f:
        for row in csv.DictReader(f):
            try:
                steps, ret = float(row["env_steps"]), float(row["eval_return_mean"])
            except (KeyError, ValueError):
                continue
            if steps > until or not math.isfinite(ret):
                continue
            c = row.get("eval_c_validity", "")
            out.append((steps, ret, float(c) if c not in ("", None) else math.nan))
    return out


def stats(rows: list[tuple[float, float, float]], expert: float) -> dict[str, str]:
    first = next((k for k, (_, r, _) in enumerate(rows) if r >= 0.9 * expert), None)
    if first is None:
        below, longest, first_at = "-", "-", "never"
    else:
        after = [r < 0.5 * expert for _, r, _ in rows[first:]]
        run = best = 0
        for low in after:
            run = run + 1 if low else 0
            best = max(best, run)
        below, longest, first_at = f"{sum(after)} of {len(after)}", str(best), f"{rows[first][0] / 1000:.0f}k"
    last = rows[-5:]
    c = [v for _, _, v in last if math.isfinite(v)]
    return {
        "first evaluation at 90% of the expert": first_at,
        "evaluations below 50% after it": below,
        "most in a row": longest,
        "mean of the last 5 / expert": f"{sum(r for _, r, _ in last) / len(last) / expert:.2f}" if last else "-",
        "C-validity, last 5": f"{sum(c) / len(c):.3f}" if c else "-",
        "last evaluation at": f"{rows[-1][0] / 1000:.0f}k" if rows else "-",
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--expert", type=float, required=True, help="the expert's return")
    parser.add_argument("--until", type=float, default=math.inf, help="leave out evaluations past this many env steps")
    parser.add_argument("runs", nargs="+", help="LABEL=CSV")
    args = parser.parse_args()
    columns = []
    for spec in args.runs:
        label, path = spec.split("=", 1)
        columns.append((label, stats(rows_of(path, args.until), args.expert)))
    keys = list(columns[0][1])
    print("| | " + " | ".join(label for label, _ in columns) + " |")
    print("|---|" + "---|" * len(columns))
    for key in keys:
        print(f"| {key} | " + " | ".join(s[key] for _, s in columns) + " |")


if __name__ == "__main__":
    main()

#!/usr/bin/env python3
"""Markdown table of the filter_vs_qp criterion benchmark.

Reads criterion's ``<target>/criterion/**/new/estimates.json`` (median.point_estimate, ns) and
the ``benchmark.json`` next to it (group and function ids), and prints, per barrier order r and
obstacle count N: the closed-form median, the clarabel same-QP median and its ratio to the
closed form, the clarabel all-constraints median and its ratio; then, if the breakdown
benchmarks ran, where clarabel's time goes (selection, setup, solve).

    python3 scripts/bench-table.py [TARGET_DIR]     # default: target

Standard library only.
"""

import json
import re
import sys
from pathlib import Path

GROUP = re.compile(r"^filter_vs_qp/r(\d+)$")
GROUP_DIR = re.compile(r"^filter_vs_qp_r(\d+)$")  # criterion's directory name for the group
COLUMNS = ("closed_form", "clarabel_same_qp", "clarabel_all_constraints")
BREAKDOWN = ("selection_only", "clarabel_setup_only")


def fmt_time(ns):
    """A duration in ns with a sensible unit."""
    if ns is None:
        return "–"
    if ns < 1e3:
        return f"{ns:.1f} ns"
    if ns < 1e6:
        return f"{ns / 1e3:.2f} µs"
    return f"{ns / 1e6:.2f} ms"


def fmt_ratio(num, den):
    if num is None or den is None or den <= 0:
        return "–"
    ratio = num / den
    return f"{ratio:.0f}×" if ratio >= 10 else f"{ratio:.1f}×"


def load(target):
    """{(r, n): {function_id: median_ns}} from the criterion output under `target`."""
    results = {}
    root = Path(target) / "criterion"
    for estimates in sorted(root.glob("**/new/estimates.json")):
        meta_path = estimates.with_name("benchmark.json")
        try:
            meta = json.loads(meta_path.read_text())
            group, function, value = meta["group_id"], meta["function_id"], meta["value_str"]
        except (OSError, ValueError, KeyError):
            # Fall back on the directory layout <group>/<function>/<value>/new/.
            parts = estimates.relative_to(root).parts
            if len(parts) < 5:
                continue
            group, function, value = parts[-5], parts[-4], parts[-3]
        match = GROUP.match(group or "") or GROUP_DIR.match(group or "")
        if not match or function not in COLUMNS + BREAKDOWN:
            continue
        try:
            median = json.loads(estimates.read_text())["median"]["point_estimate"]
            key = (int(match.group(1)), int(value))
        except (OSError, ValueError, KeyError, TypeError):
            continue
        results.setdefault(key, {})[function] = float(median)
    return results


def main(argv):
    if len(argv) > 2 or (len(argv) == 2 and argv[1] in ("-h", "--help")):
        print(__doc__.strip())
        return 0 if len(argv) == 2 else 2
    target = argv[1] if len(argv) == 2 else "target"
    results = load(target)
    if not results:
        print(f"no filter_vs_qp results under {target}/criterion", file=sys.stderr)
        return 1
    print(
        "| r | N | closed form | clarabel, same QP | ratio "
        "| clarabel, all N constraints | ratio |"
    )
    print("|--:|--:|--:|--:|--:|--:|--:|")
    for (r, n) in sorted(results):
        row = results[(r, n)]
        cf, qp, allc = (row.get(c) for c in COLUMNS)
        print(
            f"| {r} | {n} | {fmt_time(cf)} | {fmt_time(qp)} | {fmt_ratio(qp, cf)} "
            f"| {fmt_time(allc)} | {fmt_ratio(allc, cf)} |"
        )
    breakdown = [key for key in sorted(results) if all(b in results[key] for b in BREAKDOWN)]
    if breakdown:
        # Where clarabel's time goes: the nearest selection both sides share, clarabel's setup
        # (DefaultSolver::new, including the selection) and its iterations (solve()).
        print()
        print(
            "| r | N | nearest selection | clarabel setup (incl. selection) "
            "| clarabel solve() (same QP − setup) |"
        )
        print("|--:|--:|--:|--:|--:|")
        for (r, n) in breakdown:
            row = results[(r, n)]
            sel, setup, qp = row["selection_only"], row["clarabel_setup_only"], row.get(COLUMNS[1])
            solve = None if qp is None else qp - setup
            print(f"| {r} | {n} | {fmt_time(sel)} | {fmt_time(setup)} | {fmt_time(solve)} |")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))

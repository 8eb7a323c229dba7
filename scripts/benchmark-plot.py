#!/usr/bin/env python3
"""Draws the scaling plot of docs/performance.md from lprcal_bench JSON output.

    scripts/benchmark-plot.py OUT.svg BENCH_JSON [BENCH_JSON...]

Time against the number of ranges, both axes logarithmic, one series per kind
of case: lprcal's whole solve (BM_Solve), lprcal's refinement from the oracle
start (BM_RefineFromTruth), Ceres' refinement from the same start
(BM_CompareCeres, counter ceres_s), and one Schur step (BM_SchurStep). A
dotted line of slope one through the first refinement point shows what
linear growth looks like. Several JSON files may be given (the default run
and a --large run); with repetitions the median is used. Python standard
library only: the SVG is written by hand.
"""

import json
import math
import sys

UNIT_SECONDS = {"ns": 1e-9, "us": 1e-6, "ms": 1e-3, "s": 1.0}

SERIES = [
    # (label, colour, case prefix, how to read its seconds)
    ("lprcal solve from no start values", "#1f77b4", "BM_Solve/", "wall"),
    ("lprcal refinement from the oracle start", "#2ca02c", "BM_RefineFromTruth/", "wall"),
    ("Ceres refinement from the same start", "#d62728", "BM_CompareCeres/", "ceres_s"),
    ("one Schur step (linearise + solve)", "#9467bd", "BM_SchurStep/", "wall"),
]


def load_runs(paths):
    runs = []
    for path in paths:
        with open(path, encoding="utf-8") as f:
            data = json.load(f)
        entries = data.get("benchmarks", [])
        if any(r.get("run_type") == "aggregate" for r in entries):
            entries = [r for r in entries if r.get("aggregate_name") == "median"]
        runs.extend(entries)
    return runs


def seconds_of(run, how):
    if how == "wall":
        return float(run["real_time"]) * UNIT_SECONDS[run.get("time_unit", "ns")]
    value = run.get(how)
    return float(value) if isinstance(value, (int, float)) else None


def points(runs):
    out = []
    for label, colour, prefix, how in SERIES:
        series = []
        for run in runs:
            name = run.get("run_name", run["name"])
            if not name.startswith(prefix) or "solver_threads:1" in name:
                continue
            if prefix == "BM_SchurStep/" and "/dense" in name:
                continue  # dense and CHOLMOD are alike at these sizes; one line is enough
            ranges = run.get("observations")
            seconds = seconds_of(run, how)
            if not isinstance(ranges, (int, float)) or not seconds or seconds <= 0:
                continue
            series.append((float(ranges), seconds, name.split("/")[1]))
        series.sort()
        if series:
            out.append((label, colour, series))
    return out


def svg(plot):
    width, height = 760, 500
    left, right, top, bottom = 80, 250, 30, 60
    xs = [x for _, _, s in plot for x, _, _ in s]
    ys = [y for _, _, s in plot for _, y, _ in s]
    x_low, x_high = math.floor(math.log10(min(xs))), math.ceil(math.log10(max(xs)))
    y_low, y_high = math.floor(math.log10(min(ys))), math.ceil(math.log10(max(ys)))
    x_high = max(x_high, x_low + 1)
    y_high = max(y_high, y_low + 1)

    def px(x):
        return left + (math.log10(x) - x_low) / (x_high - x_low) * (width - left - right)

    def py(y):
        return height - bottom - (math.log10(y) - y_low) / (y_high - y_low) * (height - top - bottom)

    parts = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{width}" height="{height}" '
             f'font-family="sans-serif" font-size="12">',
             f'<rect width="{width}" height="{height}" fill="white"/>']
    for e in range(x_low, x_high + 1):
        x = px(10.0 ** e)
        parts.append(f'<line x1="{x:.1f}" y1="{top}" x2="{x:.1f}" y2="{height - bottom}" '
                     'stroke="#ddd"/>')
        parts.append(f'<text x="{x:.1f}" y="{height - bottom + 18}" text-anchor="middle">'
                     f'10<tspan dy="-6" font-size="9">{e}</tspan></text>')
    for e in range(y_low, y_high + 1):
        y = py(10.0 ** e)
        parts.append(f'<line x1="{left}" y1="{y:.1f}" x2="{width - right}" y2="{y:.1f}" '
                     'stroke="#ddd"/>')
        parts.append(f'<text x="{left - 8}" y="{y + 4:.1f}" text-anchor="end">'
                     f'10<tspan dy="-6" font-size="9">{e}</tspan> s</text>')
    parts.append(f'<rect x="{left}" y="{top}" width="{width - left - right}" '
                 f'height="{height - top - bottom}" fill="none" stroke="black"/>')
    parts.append(f'<text x="{(left + width - right) / 2}" y="{height - 15}" '
                 'text-anchor="middle">ranges in the drive</text>')
    parts.append(f'<text x="18" y="{(top + height - bottom) / 2}" text-anchor="middle" '
                 f'transform="rotate(-90 18 {(top + height - bottom) / 2})">time (wall)</text>')
    # Slope one through the smallest refinement point: linear growth (clipped to the frame).
    parts.append(f'<clipPath id="frame"><rect x="{left}" y="{top}" width="{width - left - right}" '
                 f'height="{height - top - bottom}"/></clipPath>')
    reference = next((s for label, _, s in plot if label.startswith("lprcal refinement")), None)
    if reference:
        x0, y0, _ = reference[0]
        x1 = 10.0 ** x_high
        y1 = y0 * x1 / x0
        parts.append(f'<line x1="{px(x0):.1f}" y1="{py(y0):.1f}" x2="{px(x1):.1f}" '
                     f'y2="{py(y1):.1f}" stroke="#2ca02c" stroke-dasharray="2,4" '
                     'clip-path="url(#frame)"/>')
    for index, (label, colour, series) in enumerate(plot):
        path = " ".join(f"{px(x):.1f},{py(y):.1f}" for x, y, _ in series)
        parts.append(f'<polyline points="{path}" fill="none" stroke="{colour}" stroke-width="2"/>')
        for x, y, site in series:
            parts.append(f'<circle cx="{px(x):.1f}" cy="{py(y):.1f}" r="4" fill="{colour}"/>')
            parts.append(f'<text x="{px(x) + 6:.1f}" y="{py(y) - 6:.1f}" font-size="10" '
                         f'fill="{colour}">{site}</text>')
        ly = top + 20 + 36 * index
        lx = width - right + 15
        parts.append(f'<line x1="{lx}" y1="{ly}" x2="{lx + 20}" y2="{ly}" stroke="{colour}" '
                     'stroke-width="2"/>')
        words = label.split(" ")
        half = (len(words) + 1) // 2
        for line_index, text in enumerate((" ".join(words[:half]), " ".join(words[half:]))):
            parts.append(f'<text x="{lx + 26}" y="{ly + 4 + 14 * line_index}">{text}</text>')
    if reference:
        ly = top + 20 + 36 * len(plot)
        lx = width - right + 15
        parts.append(f'<line x1="{lx}" y1="{ly}" x2="{lx + 20}" y2="{ly}" stroke="#2ca02c" '
                     'stroke-dasharray="2,4"/>')
        parts.append(f'<text x="{lx + 26}" y="{ly + 4}">slope one (linear)</text>')
    parts.append("</svg>")
    return "\n".join(parts) + "\n"


def main(argv):
    if len(argv) < 3:
        print(f"usage: {argv[0]} OUT.svg BENCH_JSON [BENCH_JSON...]", file=sys.stderr)
        return 2
    try:
        runs = load_runs(argv[2:])
    except (OSError, json.JSONDecodeError) as e:
        print(f"benchmark-plot: cannot read the benchmark output: {e}", file=sys.stderr)
        return 1
    plot = points(runs)
    if not plot:
        print("benchmark-plot: no case with an 'observations' counter in the input",
              file=sys.stderr)
        return 1
    with open(argv[1], "w", encoding="utf-8") as f:
        f.write(svg(plot))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))

#!/usr/bin/env python3
"""Prints the Markdown table of a lprcal_bench JSON output (docs/performance.md).

    scripts/benchmark-table.py build/bench.json

Python standard library only. With --benchmark_repetitions each case shows the
median of its repetitions (robust on a shared machine); without, its single run.
"""

import json
import math
import platform
import subprocess
import sys

UNIT_SECONDS = {"ns": 1e-9, "us": 1e-6, "ms": 1e-3, "s": 1.0}

COLUMNS = [
    "case",
    "wall time",
    "start",
    "refine",
    "LM iterations",
    "per iteration",
    "RMS error",
    "max error",
    "converged",
    "peak RSS",
    "note",
]


def duration(seconds):
    """Seconds with three significant digits in a readable unit."""
    if seconds is None or not math.isfinite(seconds):
        return ""
    for unit, scale in (("s", 1.0), ("ms", 1e-3), ("µs", 1e-6)):
        if abs(seconds) >= scale:
            return f"{seconds / scale:.3g} {unit}"
    return f"{seconds / 1e-9:.3g} ns"


def length(metres):
    if metres is None or not math.isfinite(metres):
        return ""
    return f"{metres * 1000.0:.1f} mm"


def count(value):
    if value is None or not math.isfinite(value):
        return ""
    return f"{value:.0f}"


def case_name(run):
    name = run["name"]
    base = run.get("run_name", name)
    if base.endswith("/real_time"):
        base = base[: -len("/real_time")]
    return base


def row(run):
    def counter(key):
        value = run.get(key)
        return float(value) if isinstance(value, (int, float)) else None

    wall = float(run["real_time"]) * UNIT_SECONDS[run.get("time_unit", "ns")]
    converged = counter("converged")
    rss = counter("peak_rss_mb")
    note = run.get("label", "")
    if run.get("error_occurred"):
        note = "error: " + run.get("error_message", "")
    if run["name"].startswith("BM_SchurStep"):
        cells = counter("free_coordinates"), counter("cycles")
        if None not in cells:
            note = f"{note}, {cells[0]:.0f} free coordinates, {cells[1]:.0f} cycles"
    if run["name"].startswith("BM_Solve"):
        ok, known, total = (counter(k) for k in ("transponders_ok", "transponders_known",
                                                  "transponders"))
        if None not in (ok, known, total):
            note = f"{note}; {ok:.0f} ok + {known:.0f} known of {total:.0f}"
    return [
        case_name(run),
        duration(wall),
        duration(counter("start_s")),
        duration(counter("refine_s")),
        count(counter("lm_iterations")),
        duration(counter("per_iteration_s")),
        length(counter("rms_error_m")),
        length(counter("max_error_m")),
        "" if converged is None else ("yes" if converged >= 0.5 else "**no**"),
        "" if rss is None else f"{rss:.1f} MB",
        note.replace("|", "\\|"),
    ]


COMPARE_COLUMNS = [
    "case",
    "ranges",
    "Ceres refine",
    "lprcal refine",
    "lprcal whole solve",
    "Ceres / lprcal refine",
    "Ceres / lprcal solve",
    "RMS error Ceres",
    "RMS error lprcal refine",
    "RMS error lprcal solve",
    "iterations Ceres / lprcal",
]


def compare_row(run):
    """One BM_CompareCeres case: the times and accuracies of the same run side by side."""

    def counter(key):
        value = run.get(key)
        return float(value) if isinstance(value, (int, float)) else None

    def ratio(key):
        value = counter(key)
        return "" if value is None else f"{value:.2f}"

    ranges = counter("observations")
    iterations = counter("ceres_iterations"), counter("lm_iterations")
    return [
        case_name(run),
        "" if ranges is None else f"{ranges:,.0f}".replace(",", " "),
        duration(counter("ceres_s")),
        duration(counter("lprcal_refine_s")),
        duration(counter("lprcal_total_s")),
        ratio("ceres_over_refine"),
        ratio("ceres_over_total"),
        length(counter("ceres_rms_error_m")),
        length(counter("lprcal_refine_rms_error_m")),
        length(counter("rms_error_m")),
        "" if None in iterations else f"{iterations[0]:.0f} / {iterations[1]:.0f}",
    ]


def machine_lines(context):
    lines = []
    cpus = context.get("num_cpus", "?")
    mhz = context.get("mhz_per_cpu", "?")
    build = context.get("library_build_type", "?")
    load = context.get("load_avg")
    line = f"Machine: {cpus} CPUs at {mhz} MHz, benchmark library built as {build}"
    if load:
        line += ", load average " + " / ".join(f"{x:.2f}" for x in load)
    if context.get("date"):
        line += f", run {context['date']}"
    lines.append(line + ".")
    try:
        kernel = subprocess.run(["uname", "-srm"], capture_output=True, text=True,
                                check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        kernel = " ".join((platform.system(), platform.release(), platform.machine()))
    model = "unknown CPU"
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as cpuinfo:
            for text in cpuinfo:
                if text.startswith("model name"):
                    model = text.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    lines.append(f"This machine: {model}, {kernel}.")
    return lines


def main(argv):
    if len(argv) != 2:
        print(f"usage: {argv[0]} BENCH_JSON", file=sys.stderr)
        return 2
    try:
        with open(argv[1], encoding="utf-8") as f:
            data = json.load(f)
    except (OSError, json.JSONDecodeError) as e:
        print(f"benchmark-table: cannot read {argv[1]}: {e}", file=sys.stderr)
        return 1
    runs = data.get("benchmarks", [])
    repetitions = max((int(r.get("repetitions", 1)) for r in runs), default=1)
    if any(r.get("run_type") == "aggregate" for r in runs):
        runs = [r for r in runs if r.get("aggregate_name") == "median"]
    print("| " + " | ".join(COLUMNS) + " |")
    print("|" + "|".join("---" for _ in COLUMNS) + "|")
    for run in runs:
        print("| " + " | ".join(row(run)) + " |")
    compared = [r for r in runs if r["name"].startswith("BM_CompareCeres")]
    if compared:
        print()
        print("| " + " | ".join(COMPARE_COLUMNS) + " |")
        print("|" + "|".join("---" for _ in COMPARE_COLUMNS) + "|")
        for run in compared:
            print("| " + " | ".join(compare_row(run)) + " |")
    print()
    if repetitions > 1:
        print(f"Median of {repetitions} repetitions per case.")
    for line in machine_lines(data.get("context", {})):
        print(line)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))

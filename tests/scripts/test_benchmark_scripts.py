#!/usr/bin/env python3
"""Tests of scripts/benchmark-table.py and scripts/benchmark-plot.py on a small
benchmark output made here (the shape Google Benchmark writes)."""

import json
import os
import subprocess
import sys
import tempfile
import unittest
import xml.etree.ElementTree as ElementTree

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
SVG = "{http://www.w3.org/2000/svg}"


def run(name, ranges, real_time, unit="ms", **counters):
    entry = {"name": name + "/real_time", "run_name": name + "/real_time", "run_type": "iteration",
             "repetitions": 1, "real_time": real_time, "cpu_time": real_time, "time_unit": unit,
             "observations": ranges}
    entry.update(counters)
    return entry


BENCH = {
    "context": {"num_cpus": 2, "mhz_per_cpu": 2100, "library_build_type": "release",
                "load_avg": [1.0, 1.0, 1.0], "date": "2026-12-13T16:00:00+00:00"},
    "benchmarks": [
        run("BM_Solve/seed/1", 3355, 40.0, converged=1, rms_error_m=0.011),
        run("BM_Solve/loop/5", 30376, 300.0, converged=1, rms_error_m=0.0053),
        run("BM_RefineFromTruth/seed", 3355, 2.0, lm_iterations=15, converged=1),
        run("BM_RefineFromTruth/loop", 30376, 50.0, lm_iterations=34, converged=1),
        run("BM_RefineFromTruth/port", 1.4e6, 2500.0, lm_iterations=100, converged=1),
        run("BM_SchurStep/loop/dense", 30376, 1100.0, unit="us"),
        run("BM_SchurStep/loop/cholmod", 30376, 1000.0, unit="us"),
        run("BM_CompareCeres/loop/5", 30376, 2000.0, ceres_s=0.6, lprcal_refine_s=0.2,
            lprcal_total_s=0.3, ceres_over_refine=3.0, ceres_over_total=2.0,
            ceres_rms_error_m=0.00634, lprcal_refine_rms_error_m=0.00633, rms_error_m=0.0053,
            ceres_iterations=20, lm_iterations=63),
    ],
}


class BenchmarkScripts(unittest.TestCase):
    def setUp(self):
        self.directory = tempfile.TemporaryDirectory()
        self.json_path = os.path.join(self.directory.name, "bench.json")
        with open(self.json_path, "w", encoding="utf-8") as f:
            json.dump(BENCH, f)

    def tearDown(self):
        self.directory.cleanup()

    def script(self, name, *args):
        return subprocess.run([sys.executable, os.path.join(ROOT, "scripts", name), *args],
                              capture_output=True, text=True, check=False)

    def test_table_has_the_ceres_comparison_with_its_ratios(self):
        result = self.script("benchmark-table.py", self.json_path)
        self.assertEqual(result.returncode, 0, result.stderr)
        rows = [line for line in result.stdout.splitlines()
                if line.startswith("| BM_CompareCeres/loop/5")]
        # Once in the main table, once in the comparison table.
        self.assertEqual(len(rows), 2, result.stdout)
        compare = [cell.strip() for cell in rows[1].strip("|").split("|")]
        self.assertEqual(compare[1], "30 376")
        self.assertEqual(compare[2], "600 ms")
        self.assertEqual(compare[5], "3.00")
        self.assertEqual(compare[6], "2.00")
        self.assertEqual(compare[-1], "20 / 63")

    def test_plot_draws_one_point_per_case_and_a_line_per_series(self):
        out = os.path.join(self.directory.name, "plot.svg")
        result = self.script("benchmark-plot.py", out, self.json_path)
        self.assertEqual(result.returncode, 0, result.stderr)
        tree = ElementTree.parse(out)
        polylines = tree.getroot().findall(f"{SVG}polyline")
        circles = tree.getroot().findall(f"{SVG}circle")
        # solve (2), refine (3), Ceres (1), Schur step without its dense twin (1)
        self.assertEqual(len(polylines), 4)
        self.assertEqual(len(circles), 7)
        # Larger drives further right: the refinement series is drawn in order of ranges.
        refine = polylines[1].get("points").split()
        xs = [float(p.split(",")[0]) for p in refine]
        self.assertEqual(xs, sorted(xs))
        self.assertEqual(len(xs), 3)

    def test_plot_refuses_input_without_range_counts(self):
        path = os.path.join(self.directory.name, "empty.json")
        with open(path, "w", encoding="utf-8") as f:
            json.dump({"benchmarks": [{"name": "BM_Other", "real_time": 1.0}]}, f)
        result = self.script("benchmark-plot.py", os.path.join(self.directory.name, "x.svg"), path)
        self.assertEqual(result.returncode, 1)
        self.assertIn("observations", result.stderr)


if __name__ == "__main__":
    unittest.main()

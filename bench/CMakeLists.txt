# Google Benchmark cases (see docs/performance.md).

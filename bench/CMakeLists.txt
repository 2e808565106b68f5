# Benchmarks: build in Release (scripts/bench.sh) and record the printed tables in BENCHMARKS.md.

# Benchmarks: build in Release (scripts/bench.sh) and record the printed tables in BENCHMARKS.md.
add_executable(bench_freqresp freqresp_bench.cpp)
target_link_libraries(bench_freqresp PRIVATE fdtune::engine fdtune_warnings)
add_executable(bench_sdp sdp_bench.cpp)
target_link_libraries(bench_sdp PRIVATE fdtune::engine fdtune_warnings)
add_executable(bench_design design_bench.cpp)
target_link_libraries(bench_design PRIVATE fdtune::engine fdtune_warnings)

# Benchmarks: build in Release (scripts/bench.sh) and record the printed tables in BENCHMARKS.md.
add_executable(bench_freqresp freqresp_bench.cpp)
target_link_libraries(bench_freqresp PRIVATE fdtune::engine fdtune_warnings)
add_executable(bench_sdp sdp_bench.cpp)
target_link_libraries(bench_sdp PRIVATE fdtune::engine fdtune_warnings)
add_executable(bench_rig rig_bench.cpp)
target_link_libraries(bench_rig PRIVATE fdtune::models fdtune_warnings)
target_compile_definitions(bench_rig PRIVATE FDTUNE_SOURCE_DIR="${PROJECT_SOURCE_DIR}")

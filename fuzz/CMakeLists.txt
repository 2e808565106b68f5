# libFuzzer target on the request/JSON path (clang only; configure with -DFDTUNE_FUZZ=ON).
# Every fdtune translation unit is compiled with ASan/UBSan and fuzzer coverage (top-level
# CMakeLists.txt); this target links the libFuzzer driver. Run:
#   mkdir -p build-fuzz/corpus && build-fuzz/bin/request_fuzz -max_total_time=600 build-fuzz/corpus fuzz/corpus
add_executable(request_fuzz request_fuzz.cpp)
target_link_libraries(request_fuzz PRIVATE fdtune::server fdtune_warnings)
target_link_options(request_fuzz PRIVATE -fsanitize=fuzzer)
target_compile_definitions(request_fuzz PRIVATE FDTUNE_SOURCE_DIR="${PROJECT_SOURCE_DIR}")

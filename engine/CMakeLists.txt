# engine: pure numerics (Eigen) plus its own JSON/CSV/MAT codecs. No Simbody, no networking.
add_library(engine
  src/types.cpp
  src/frequency_response.cpp
  src/lti.cpp
  src/linalg.cpp
  src/interconnect.cpp
  src/discretize.cpp
  src/reduction.cpp
  src/analysis.cpp
  src/loop_analysis.cpp
  src/weights.cpp
  src/codec_analysis.cpp
  src/codec_json.cpp
  src/codec_csv.cpp
  src/codec_mat.cpp
  src/file_io.cpp
  src/parallel.cpp
  src/sdp/ipm_core.cpp
  src/sdp/interior_point.cpp
  src/sdp/interior_point_start.cpp
  src/sdp/interior_point_step.cpp
  src/sdp/lane_buffer.cpp
  src/sdp/options.cpp
  src/sdp/problem.cpp
  src/sdp/sdpa_format.cpp
  src/sdp/frequency_block.cpp
  src/sdp/frequency_kernels_store.cpp
  src/sdp/frequency_kernels_start.cpp
  src/sdp/frequency_kernels_residual.cpp
  src/sdp/frequency_kernels_schur.cpp
  src/sdp/frequency_kernels_direction.cpp
  src/sdp/frequency_map.cpp
  src/sdp/frequency_sdpa.cpp
  src/sdp/frequency_lmi.cpp
  src/excitation.cpp
  src/frf_estimation.cpp
  src/kinematic_error.cpp
  src/identification/levenberg_marquardt.cpp
  src/identification/elastic_joint.cpp
  src/identification/uncertainty.cpp
  src/synthesis/spec.cpp
  src/synthesis/pid_tune.cpp
  src/synthesis/parametrization.cpp
  src/synthesis/convex_step.cpp
  src/synthesis/certify.cpp
  src/synthesis/design.cpp
  src/synthesis/design_json.cpp
  src/synthesis/design_report.cpp
  src/synthesis/export.cpp
)
add_library(fdtune::engine ALIAS engine)
target_include_directories(engine PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(engine
  PUBLIC Eigen3::Eigen nlohmann_json::nlohmann_json
  PRIVATE PkgConfig::MATIO Threads::Threads fdtune_warnings)

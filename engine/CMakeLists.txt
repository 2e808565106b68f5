# engine: pure numerics (Eigen) plus its own JSON/CSV/MAT codecs. No Simbody, no networking.

# The SDP solver's translation units: compiled into the engine for baseline x86-64 and, with
# FDTUNE_ISA_DISPATCH, once more per instruction-set level (below). They hold no state shared
# across solves (the thread pool, the lane-buffer recycling and the option checks stay in the
# engine's own files).
set(FDTUNE_SOLVER_SOURCES
  src/sdp/ipm_core.cpp
  src/sdp/interior_point.cpp
  src/sdp/interior_point_start.cpp
  src/sdp/interior_point_step.cpp
  src/sdp/problem.cpp
  src/sdp/frequency_block.cpp
  src/sdp/frequency_kernels_store.cpp
  src/sdp/frequency_kernels_start.cpp
  src/sdp/frequency_kernels_residual.cpp
  src/sdp/frequency_kernels_schur.cpp
  src/sdp/frequency_kernels_direction.cpp
  src/sdp/frequency_map.cpp
  src/sdp/frequency_lmi.cpp
)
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
  ${FDTUNE_SOLVER_SOURCES}
  src/sdp/isa.cpp
  src/sdp/lane_buffer.cpp
  src/sdp/options.cpp
  src/sdp/sdpa_format.cpp
  src/sdp/frequency_sdpa.cpp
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

# Instruction-set dispatch (docs/SOLVER.md, "Instruction-set dispatch"): the solver's sources once
# more per level, each level partially linked (ld -r) into one object whose symbols objcopy makes
# local except its entry table fdtune_isa_<level>. So the level's copies of fdtune's, Eigen's and
# the standard library's inline functions and templates are its own and never stand in for the
# baseline's (or another level's) at link time; the section groups go too, else the final link
# would still merge them by name. Eigen is configured as in the baseline in the copies (isa_eigen.h),
# so that the matrices the two sides hand each other are allocated and laid out alike.
# (the definitions on isa.cpp alone: the engine's other files compile as without dispatch)
if(FDTUNE_NATIVE)
  set_source_files_properties(src/sdp/isa.cpp PROPERTIES COMPILE_DEFINITIONS FDTUNE_ISA_NATIVE=1)
elseif(FDTUNE_ISA_DISPATCH)
  set(isa_definitions)
  foreach(level ${FDTUNE_ISA_LEVELS})
    if(NOT level MATCHES "^v[34]$")
      message(FATAL_ERROR "FDTUNE_ISA_LEVELS: unknown level \"${level}\" (expected v3 and/or v4)")
    endif()
    list(APPEND isa_definitions FDTUNE_ISA_HAVE_${level}=1)
  endforeach()
  set_source_files_properties(src/sdp/isa.cpp PROPERTIES COMPILE_DEFINITIONS "${isa_definitions}")
  foreach(level ${FDTUNE_ISA_LEVELS})
    set(lib engine_isa_${level})
    add_library(${lib} OBJECT ${FDTUNE_SOLVER_SOURCES} src/sdp/isa_entry.cpp)
    target_include_directories(${lib} PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/include)
    target_link_libraries(${lib} PRIVATE Eigen3::Eigen nlohmann_json::nlohmann_json Threads::Threads fdtune_warnings)
    target_compile_definitions(${lib} PRIVATE FDTUNE_ISA_SYMBOL=fdtune_isa_${level} FDTUNE_ISA_NAME="x86-64-${level}")
    # (GCC 12's AVX-512 intrinsic headers trip -W(maybe-)uninitialized inside Eigen, as with FDTUNE_NATIVE;
    # -fno-gnu-unique: the static locals of inline functions as weak symbols, which objcopy can make local)
    target_compile_options(${lib} PRIVATE -march=x86-64-${level} -include ${CMAKE_CURRENT_SOURCE_DIR}/src/sdp/isa_eigen.h
                                          -Wno-maybe-uninitialized -Wno-uninitialized
                                          $<$<CXX_COMPILER_ID:GNU>:-fno-gnu-unique>)
    if(BUILD_SHARED_LIBS)
      set_target_properties(${lib} PROPERTIES POSITION_INDEPENDENT_CODE ON)
    endif()
    set(obj ${CMAKE_CURRENT_BINARY_DIR}/solver_${level}.o)
    add_custom_command(OUTPUT ${obj}
      COMMAND ${CMAKE_LINKER} -r -o ${obj}.partial $<TARGET_OBJECTS:${lib}>
      COMMAND ${CMAKE_OBJCOPY} --remove-section=.group --keep-global-symbol=fdtune_isa_${level} ${obj}.partial ${obj}
      COMMAND ${CMAKE_COMMAND} -E remove ${obj}.partial
      DEPENDS ${lib} $<TARGET_OBJECTS:${lib}>
      COMMAND_EXPAND_LISTS VERBATIM
      COMMENT "Linking the solver's x86-64-${level} copy into ${obj}")
    set_source_files_properties(${obj} PROPERTIES EXTERNAL_OBJECT TRUE GENERATED TRUE)
    target_sources(engine PRIVATE ${obj})
    set_property(GLOBAL APPEND PROPERTY FDTUNE_ISA_OBJECTS ${obj})
  endforeach()
endif()

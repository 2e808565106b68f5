# Runs the fdtune binary with a missing option; it must exit with status 2 and name the problem
# in one line on stderr.
execute_process(COMMAND ${FDTUNE} analyze --frf x.json RESULT_VARIABLE rc OUTPUT_VARIABLE out ERROR_VARIABLE err)
if(NOT rc EQUAL 2)
  message(FATAL_ERROR "expected exit status 2, got '${rc}' (stderr: ${err})")
endif()
if(NOT err STREQUAL "fdtune: analyze: --controller: missing\n")
  message(FATAL_ERROR "unexpected stderr: '${err}'")
endif()
if(NOT out STREQUAL "")
  message(FATAL_ERROR "unexpected stdout: '${out}'")
endif()

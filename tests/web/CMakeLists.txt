# The web page in headless Chromium against a live `fdtune serve` (tests/web/run.mjs). Exit 77 =
# skipped, when /usr/bin/chromium or npm playwright-core (`npm ci`) is absent; scripts/test.sh
# installs both.
find_program(FDTUNE_NODE node)
if(FDTUNE_NODE)
  add_test(NAME web.browser
           COMMAND ${FDTUNE_NODE} ${CMAKE_CURRENT_SOURCE_DIR}/run.mjs --fdtune $<TARGET_FILE:fdtune>
                   --artifacts ${PROJECT_BINARY_DIR}/web-artifacts)
  set_tests_properties(web.browser PROPERTIES SKIP_RETURN_CODE 77 TIMEOUT 900 RUN_SERIAL TRUE)
else()
  message(STATUS "web.browser test not registered: node not found")
endif()

# The web map (server/web/) in a real browser: headless Debian chromium driven by puppeteer-core
# (tests/web/run.sh installs it with `npm ci` from the committed lock file when missing) against
# the real `locd --demo --http-listen 127.0.0.1:0`. Writes the screenshot build/web_map.png
# (docs/web_map.png is one). deploy/install-deps.sh installs chromium, nodejs and npm.
find_program(LOCD_CHROMIUM NAMES chromium chromium-browser)
if(NOT LOCD_CHROMIUM)
  message(FATAL_ERROR "chromium not found: deploy/install-deps.sh installs it (web_map_browser_test)")
endif()
add_test(NAME web_map_browser_test
         COMMAND ${CMAKE_COMMAND} -E env LOCD_CHROMIUM=${LOCD_CHROMIUM}
                 ${PROJECT_SOURCE_DIR}/tests/web/run.sh map_test.js --locd $<TARGET_FILE:locd>
                 --screenshot ${PROJECT_BINARY_DIR}/web_map.png --log ${PROJECT_BINARY_DIR}/web_map_test_locd.log)
# Serial: a browser and a daemon with its demo fleet on a 2-core machine.
set_tests_properties(web_map_browser_test PROPERTIES TIMEOUT 300 RUN_SERIAL TRUE)

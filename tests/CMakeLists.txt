include(GoogleTest)

# locd_add_test(NAME SOURCES... [LIBS ...]): one GoogleTest binary per unit.
function(locd_add_test name)
  cmake_parse_arguments(ARG "" "" "SOURCES;LIBS" ${ARGN})
  add_executable(${name} ${ARG_SOURCES})
  target_link_libraries(${name} PRIVATE locd_core ${ARG_LIBS} GTest::gtest GTest::gtest_main locd_warnings)
  target_compile_definitions(${name} PRIVATE
    LOCD_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
    LOCD_BINARY_DIR="${PROJECT_BINARY_DIR}")
  gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 600)
endfunction()

locd_add_test(core_common_test SOURCES core/common_test.cc)
locd_add_test(core_filter_spec_test SOURCES core/filter_spec_test.cc)

include(${CMAKE_CURRENT_SOURCE_DIR}/rfid.cmake)
include(${CMAKE_CURRENT_SOURCE_DIR}/wifi.cmake)
include(${CMAKE_CURRENT_SOURCE_DIR}/sim.cmake)
include(${CMAKE_CURRENT_SOURCE_DIR}/deploy.cmake)
if(LOCD_BUILD_SERVER)
  include(${CMAKE_CURRENT_SOURCE_DIR}/proto.cmake)
  include(${CMAKE_CURRENT_SOURCE_DIR}/server.cmake)
  include(${CMAKE_CURRENT_SOURCE_DIR}/clients.cmake)
  include(${CMAKE_CURRENT_SOURCE_DIR}/web.cmake)
  include(${CMAKE_CURRENT_SOURCE_DIR}/fuzz.cmake)
endif()
if(LOCD_BUILD_BENCHMARKS)
  find_package(benchmark REQUIRED)
  include(${CMAKE_CURRENT_SOURCE_DIR}/bench.cmake)
endif()
add_subdirectory(python)

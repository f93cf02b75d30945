cmake_minimum_required(VERSION 3.25)
project(locd VERSION 0.1.0 LANGUAGES CXX)

option(LOCD_BUILD_TESTS "Build the tests" ON)
option(LOCD_BUILD_BENCHMARKS "Build the Google Benchmark programs" ON)
option(LOCD_BUILD_SERVER "Build proto/, server/, the gRPC clients and the locd executable (needs gRPC)" ON)
option(LOCD_FUZZ "Build the libFuzzer targets of tests/fuzz (needs clang; instruments every target)" OFF)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE RelWithDebInfo)
endif()

find_package(Threads REQUIRED)
find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(nlohmann_json 3.10 REQUIRED)
find_package(yaml-cpp REQUIRED)
find_package(spdlog REQUIRED)

# LOCD_FUZZ: every target is compiled with coverage instrumentation and ASan/UBSan, so the
# fuzzers see and check the libraries they call (tests/fuzz/CMakeLists.txt, tests/fuzz/run.sh).
if(LOCD_FUZZ)
  include(${PROJECT_SOURCE_DIR}/tests/fuzz/instrument.cmake)
endif()

# Every name given to target_link_libraries must be a CMake target: an area (folder) that is
# missing, or a target renamed in one place only, is an error at configure time instead of a
# silent `-lname` or a feature left out.
set(CMAKE_LINK_LIBRARIES_ONLY_TARGETS ON)

# Common warnings for our own targets.
add_library(locd_warnings INTERFACE)
target_compile_options(locd_warnings INTERFACE -Wall -Wextra -Wpedantic -Wno-unused-parameter)

add_subdirectory(core)
if(LOCD_BUILD_SERVER)
  find_package(Protobuf REQUIRED)
  find_package(gRPC CONFIG REQUIRED)
  add_subdirectory(proto)
  add_subdirectory(server)
endif()
add_subdirectory(clients)
if(LOCD_BUILD_SERVER)
  # The composition root: `locd` = server/ (locd_server) + clients/demo (locd_demo_fleet).
  add_subdirectory(server/daemon)
endif()

if(LOCD_BUILD_TESTS)
  enable_testing()
  find_package(GTest REQUIRED)
  add_subdirectory(tests)
endif()
if(LOCD_FUZZ)
  add_subdirectory(tests/fuzz)
endif()

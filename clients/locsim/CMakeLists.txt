# locsim: the offline simulator/evaluator (core/sim + the filters).
add_executable(locsim main.cc)
# CLI11 is header-only (/usr/include/CLI/CLI.hpp); Debian ships no usable config for it.
target_link_libraries(locsim PRIVATE locd_sim Threads::Threads locd_warnings)

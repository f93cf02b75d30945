# clients/: one folder, one target (docs/clients.md). Executables land in build/clients/.
set(CMAKE_RUNTIME_OUTPUT_DIRECTORY ${CMAKE_CURRENT_BINARY_DIR})
add_subdirectory(locsim)
if(LOCD_BUILD_SERVER)
  add_subdirectory(client)
  add_subdirectory(sink)
  add_subdirectory(locctl)
  add_subdirectory(demo)
endif()

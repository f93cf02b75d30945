# clients/: one folder, one target (docs/clients.md). The executables land in build/clients/
# (build/clients/locctl, build/clients/locsim, build/clients/grpc_sink), so the binary
# directories of the folders that share an executable's name get a ".d".
set(CMAKE_RUNTIME_OUTPUT_DIRECTORY ${CMAKE_CURRENT_BINARY_DIR})
add_subdirectory(locsim ${CMAKE_CURRENT_BINARY_DIR}/locsim.d)
if(LOCD_BUILD_SERVER)
  add_subdirectory(client)
  add_subdirectory(sink)
  add_subdirectory(locctl ${CMAKE_CURRENT_BINARY_DIR}/locctl.d)
  add_subdirectory(demo)
endif()
if(LOCD_BUILD_SERVER)
  add_subdirectory(python)
endif()

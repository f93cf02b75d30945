# locd_web_assets: the web map (index.html, app.js, app.css: plain HTML + JS + CSS, canvas 2D,
# no framework, no build toolchain) embedded in the binary. The sources stay files here; at
# build time embed_assets.cmake writes them into a generated .cc as byte arrays. locd_server
# links it and serves them on --http-listen at "/", "/app.js" and "/app.css".
set(LOCD_WEB_ASSETS "/=index.html" "/app.js=app.js" "/app.css=app.css")
set(LOCD_WEB_FILES "")
foreach(entry IN LISTS LOCD_WEB_ASSETS)
  string(REGEX REPLACE "^[^=]*=" "" file "${entry}")
  list(APPEND LOCD_WEB_FILES "${CMAKE_CURRENT_SOURCE_DIR}/${file}")
endforeach()
set(LOCD_WEB_GENERATED "${CMAKE_CURRENT_BINARY_DIR}/web_assets_data.cc")
add_custom_command(
  OUTPUT "${LOCD_WEB_GENERATED}"
  COMMAND "${CMAKE_COMMAND}" "-DOUT=${LOCD_WEB_GENERATED}" "-DSRC_DIR=${CMAKE_CURRENT_SOURCE_DIR}"
          "-DASSETS=${LOCD_WEB_ASSETS}" -P "${CMAKE_CURRENT_SOURCE_DIR}/embed_assets.cmake"
  DEPENDS "${CMAKE_CURRENT_SOURCE_DIR}/embed_assets.cmake" ${LOCD_WEB_FILES}
  COMMENT "Embedding the web map (server/web/) into web_assets_data.cc"
  VERBATIM)
add_library(locd_web_assets STATIC "${LOCD_WEB_GENERATED}")
target_include_directories(locd_web_assets PUBLIC ${PROJECT_SOURCE_DIR})
target_compile_features(locd_web_assets PUBLIC cxx_std_20)
target_link_libraries(locd_web_assets PRIVATE locd_warnings)

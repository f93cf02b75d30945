# locd Python client (clients/python): stages an importable package in the build tree,
#   ${CMAKE_CURRENT_BINARY_DIR}/locd/           the sources of clients/python/locd (copied)
#   ${CMAKE_CURRENT_BINARY_DIR}/locd/v1/        *_pb2.py / *_pb2_grpc.py generated from proto/
# so that PYTHONPATH=build/clients/python makes `import locd` work, and
# `pip install build/clients/python` installs the package with its stubs (docs/clients.md).
# The stubs need Debian's protoc (proto3 `optional`) and grpc_python_plugin
# (protobuf-compiler-grpc); without the plugin the target is skipped.
find_program(LOCD_GRPC_PYTHON_PLUGIN grpc_python_plugin)
if(NOT LOCD_GRPC_PYTHON_PLUGIN)
  message(STATUS "grpc_python_plugin not found: Python client (clients/python) not built")
  return()
endif()

set(LOCD_PY_PROTOS resources events ingest admin query watch)
set(LOCD_PY_SOURCES
  __init__.py
  _convert.py
  client.py
  errors.py
  ingest.py
  types.py
)
set(LOCD_PY_DIR ${CMAKE_CURRENT_BINARY_DIR})
list(GET Protobuf_INCLUDE_DIRS 0 LOCD_PY_WKT_DIR)
if(TARGET protobuf::protoc)
  set(LOCD_PY_PROTOC $<TARGET_FILE:protobuf::protoc>)
else()
  set(LOCD_PY_PROTOC ${Protobuf_PROTOC_EXECUTABLE})
endif()

set(LOCD_PY_PROTO_ABS)
set(LOCD_PY_GEN)
foreach(p ${LOCD_PY_PROTOS})
  list(APPEND LOCD_PY_PROTO_ABS ${PROJECT_SOURCE_DIR}/proto/locd/v1/${p}.proto)
  list(APPEND LOCD_PY_GEN ${LOCD_PY_DIR}/locd/v1/${p}_pb2.py ${LOCD_PY_DIR}/locd/v1/${p}_pb2_grpc.py)
endforeach()
add_custom_command(
  OUTPUT ${LOCD_PY_GEN} ${LOCD_PY_DIR}/locd/v1/__init__.py
  COMMAND ${CMAKE_COMMAND} -E make_directory ${LOCD_PY_DIR}/locd/v1
  COMMAND ${LOCD_PY_PROTOC}
    --proto_path=${PROJECT_SOURCE_DIR}/proto
    --proto_path=${LOCD_PY_WKT_DIR}
    --python_out=${LOCD_PY_DIR}
    --grpc_out=${LOCD_PY_DIR}
    --plugin=protoc-gen-grpc=${LOCD_GRPC_PYTHON_PLUGIN}
    ${LOCD_PY_PROTO_ABS}
  COMMAND ${CMAKE_COMMAND} -E touch ${LOCD_PY_DIR}/locd/v1/__init__.py
  DEPENDS ${LOCD_PY_PROTO_ABS}
  COMMENT "Generating Python stubs of proto/locd/v1 for clients/python"
  VERBATIM)

set(LOCD_PY_COPIED)
foreach(f ${LOCD_PY_SOURCES})
  add_custom_command(
    OUTPUT ${LOCD_PY_DIR}/locd/${f}
    COMMAND ${CMAKE_COMMAND} -E copy ${CMAKE_CURRENT_SOURCE_DIR}/locd/${f} ${LOCD_PY_DIR}/locd/${f}
    DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/locd/${f}
    VERBATIM)
  list(APPEND LOCD_PY_COPIED ${LOCD_PY_DIR}/locd/${f})
endforeach()
foreach(f pyproject.toml setup.py README.md)
  add_custom_command(
    OUTPUT ${LOCD_PY_DIR}/${f}
    COMMAND ${CMAKE_COMMAND} -E copy ${CMAKE_CURRENT_SOURCE_DIR}/${f} ${LOCD_PY_DIR}/${f}
    DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/${f}
    VERBATIM)
  list(APPEND LOCD_PY_COPIED ${LOCD_PY_DIR}/${f})
endforeach()

add_custom_target(locd_python ALL DEPENDS ${LOCD_PY_GEN} ${LOCD_PY_COPIED})

# python_client_test: pytest of clients/python against the real locd binary (tests/python/).
# Debian's interpreter (/usr/bin/python3) has python3-grpcio, -protobuf and -pytest.
if(NOT TARGET locd_python OR NOT TARGET locd)
  return()
endif()
set(LOCD_PY_INTERPRETER /usr/bin/python3 CACHE FILEPATH "Python with grpcio, protobuf and pytest")
add_test(NAME python_client_test
  COMMAND ${LOCD_PY_INTERPRETER} -m pytest -q -p no:cacheprovider ${CMAKE_CURRENT_SOURCE_DIR}
  WORKING_DIRECTORY ${CMAKE_CURRENT_BINARY_DIR})
set_tests_properties(python_client_test PROPERTIES
  TIMEOUT 300
  ENVIRONMENT "PYTHONPATH=${PROJECT_BINARY_DIR}/clients/python;LOCD_BIN=$<TARGET_FILE:locd>;PYTHONDONTWRITEBYTECODE=1")

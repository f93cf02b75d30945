# Tests of proto/: the core <-> locd.v1 conversion library (gRPC-free). Included from
# tests/CMakeLists.txt when LOCD_BUILD_SERVER is on.
locd_add_test(proto_convert_test SOURCES proto/convert_test.cc LIBS locd_convert)

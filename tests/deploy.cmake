# Tests of deploy/: the Kubernetes manifests, nginx.conf, the Dockerfile and compose.yaml
# cross-checked (python3-yaml, Debian's /usr/bin/python3), and the tenant-sharded scale-out on
# nginx. The container image is a script only (deploy/container-test.sh: it builds locd inside
# the image, too slow for every CI run; docs/testing.md has its time).
add_test(NAME deploy_k8s_manifests_test
         COMMAND /usr/bin/python3 ${PROJECT_SOURCE_DIR}/tests/deploy/k8s_manifests_test.py ${PROJECT_SOURCE_DIR})
set_tests_properties(deploy_k8s_manifests_test PROPERTIES TIMEOUT 60)
# Three real replicas behind real nginx on 127.0.0.1, 20 tenants, then grown to four with the
# moved tenants carried over by locd-tenant (deploy/scale-out-test.sh; ~40 s).
find_program(LOCD_NGINX nginx PATHS /usr/sbin)
if(NOT LOCD_NGINX)
  message(FATAL_ERROR "nginx not found: deploy/install-deps.sh installs it (deploy_scale_out_test)")
endif()
add_test(NAME deploy_scale_out_test
         COMMAND ${CMAKE_COMMAND} -E env LOCD_BUILD_DIR=${PROJECT_BINARY_DIR} TENANTS=20
                 ${PROJECT_SOURCE_DIR}/deploy/scale-out-test.sh)
set_tests_properties(deploy_scale_out_test PROPERTIES TIMEOUT 300 RUN_SERIAL TRUE)
# The durable-vs-ephemeral ingest benchmark, short (deploy/bench-durable.sh: the figures in
# docs/performance.md come from its default run; this keeps the script working, ~10 s).
add_test(NAME deploy_bench_durable_smoke
         COMMAND ${CMAKE_COMMAND} -E env LOCD_BUILD_DIR=${PROJECT_BINARY_DIR} DEVICES=20 ROUNDS=1 DURATION=1
                 TENANTS=2 OUT=${PROJECT_BINARY_DIR}/bench-durable-smoke ${PROJECT_SOURCE_DIR}/deploy/bench-durable.sh)
set_tests_properties(deploy_bench_durable_smoke PROPERTIES TIMEOUT 120
                     PASS_REGULAR_EXPRESSION "20 vehicles: median rate ratio durable/ephemeral [0-9.]+")
# The estimators' robustness sweep, short (deploy/accuracy_sweep.py; docs/accuracy.md has the
# full run): five hard variants, one run each; fails on a crash, a failed event or a NaN.
add_test(NAME accuracy_sweep_smoke
         COMMAND /usr/bin/python3 ${PROJECT_SOURCE_DIR}/deploy/accuracy_sweep.py --locsim $<TARGET_FILE:locsim> --runs 1
                 "--only=1.5 m/s|0.5 m|rectangle 0.3 x 0.1 m, rotated 30 deg|30 %|4x noise"
         WORKING_DIRECTORY ${PROJECT_SOURCE_DIR})
set_tests_properties(accuracy_sweep_smoke PROPERTIES TIMEOUT 300)

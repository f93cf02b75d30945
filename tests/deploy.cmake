# Tests of deploy/: the Kubernetes manifests, nginx.conf, the Dockerfile and compose.yaml
# cross-checked (python3-yaml, Debian's /usr/bin/python3). The container image and the
# three-replica scale-out run as scripts (deploy/container-test.sh, deploy/scale-out-test.sh):
# docs/testing.md says how long each takes.
add_test(NAME deploy_k8s_manifests_test
         COMMAND /usr/bin/python3 ${PROJECT_SOURCE_DIR}/tests/deploy/k8s_manifests_test.py ${PROJECT_SOURCE_DIR})
set_tests_properties(deploy_k8s_manifests_test PROPERTIES TIMEOUT 60)

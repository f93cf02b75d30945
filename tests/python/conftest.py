"""Fixtures of the Python client tests: a real `locd` child process on a free loopback port.

The binary comes from $LOCD_BIN (set by ctest, tests/python/CMakeLists.txt); `locd` must be
importable (PYTHONPATH=build/clients/python).
"""

import os
import socket
import subprocess
import tempfile
import time

import pytest

import locd

ADMIN_KEY = "py-test-admin-key-0123456789"


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class LocdProcess:
    """`locd --listen 127.0.0.1:PORT <args>`; start() waits (bounded) until it answers."""

    def __init__(self, args, port=None):
        self.bin = os.environ.get("LOCD_BIN", "build/server/locd")
        if not os.access(self.bin, os.X_OK):
            pytest.fail(f"LOCD_BIN={self.bin!r} is not an executable locd")
        self.args = list(args)
        self.port = port or free_port()
        self.address = f"127.0.0.1:{self.port}"
        self.log = tempfile.NamedTemporaryFile(prefix="locd_py_", suffix=".log", delete=False)
        self.proc = None

    def start(self, key="", timeout=30.0, **client_args):
        """``client_args``: how the readiness probe connects (e.g. tls=True, ca_file=...)."""
        self.proc = subprocess.Popen(
            [self.bin, "--listen", self.address, "--log-level", "warn", "--shutdown-grace-ms", "500"]
            + self.args,
            stdout=self.log, stderr=subprocess.STDOUT)
        deadline = time.monotonic() + timeout
        # First the TCP port (a gRPC channel that failed to connect backs off for >= 1 s).
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                pytest.fail(f"locd exited with {self.proc.returncode}: {self.output()}")
            try:
                socket.create_connection(("127.0.0.1", self.port), timeout=1.0).close()
                break
            except OSError:
                time.sleep(0.02)
        c = locd.Client(self.address, key=key, timeout=2.0, **client_args)
        try:
            while time.monotonic() < deadline:
                if self.proc.poll() is not None:
                    pytest.fail(f"locd exited with {self.proc.returncode}: {self.output()}")
                try:
                    c._admin.ListTenants(locd.v1.admin_pb2.ListTenantsRequest(),
                                         metadata=c.metadata(), timeout=2.0)
                    return self
                except Exception as e:  # noqa: BLE001 - grpc.RpcError
                    if e.code().name not in ("UNAVAILABLE", "DEADLINE_EXCEEDED"):
                        return self  # it answers (e.g. UNAUTHENTICATED without a key)
                time.sleep(0.05)
        finally:
            c.close()
        pytest.fail(f"locd did not answer within {timeout} s: {self.output()}")

    def stop(self, timeout=20.0):
        if self.proc is not None and self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self.proc = None

    def output(self):
        with open(self.log.name, errors="replace") as f:
            return f.read()[-4000:]


@pytest.fixture(scope="module")
def server():
    p = LocdProcess(["--insecure-dev", "--ephemeral"]).start()
    yield p
    p.stop()


@pytest.fixture
def client(server):
    c = locd.Client(server.address, timeout=10.0)
    yield c
    c.close()


SITE_MAP = {
    "tag_grids": [{"id_prefix": "T", "origin_x": 0, "origin_y": 0, "pitch": 1.0,
                   "rows": 10, "cols": 30}],
    "zones": [{"id": "dock", "polygon": [{"x": 2, "y": -5}, {"x": 20, "y": -5},
                                         {"x": 20, "y": 5}, {"x": 2, "y": 5}]}],
}

_counter = [0]


@pytest.fixture
def site(client):
    """A fresh tenant + site (with a zone "dock" over x in [2, 20]) and two odometry devices
    "agv-1" and "agv-2", both set to (0, 0, 0)."""
    _counter[0] += 1
    tenant = client.create_tenant(f"t{_counter[0]}", display_name="py test")
    s = client.create_site(tenant, "w1", map=SITE_MAP)
    for d in ("agv-1", "agv-2"):
        client.create_device(s, d, kind="VEHICLE", filter="odometry")
    return s


def t0() -> float:
    """A device time base in the past (event times must not be ahead of the server clock)."""
    return time.time() - 3600.0

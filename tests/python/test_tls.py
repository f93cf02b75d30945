"""The Python client over TLS and mutual TLS against a real locd (--tls-cert/--tls-key and
--tls-client-ca), with certificates made by the openssl CLI for this test run."""

import os
import subprocess

import pytest

import locd
from conftest import LocdProcess


def _make_cert(directory, name, cn):
    key, cert = os.path.join(directory, f"{name}.key"), os.path.join(directory, f"{name}.pem")
    subprocess.run(["openssl", "req", "-x509", "-newkey", "rsa:2048", "-nodes", "-keyout", key, "-out", cert,
                    "-days", "2", "-subj", f"/CN={cn}",
                    "-addext", "subjectAltName=DNS:localhost,IP:127.0.0.1"],
                   check=True, capture_output=True)
    return cert, key


@pytest.fixture(scope="module")
def certs(tmp_path_factory):
    d = str(tmp_path_factory.mktemp("locd_py_tls"))
    server_cert, server_key = _make_cert(d, "server", "localhost")
    client_cert, client_key = _make_cert(d, "client", "py-client")   # its own CA: self-signed
    other_cert, other_key = _make_cert(d, "other", "not-trusted")
    return {"dir": d, "server": (server_cert, server_key), "client": (client_cert, client_key),
            "other": (other_cert, other_key)}


@pytest.fixture(scope="module")
def tls_server(certs):
    cert, key = certs["server"]
    p = LocdProcess(["--insecure-dev", "--ephemeral", "--tls-cert", cert, "--tls-key", key])
    p.start(tls=True, ca_file=cert)
    yield p
    p.stop()


@pytest.fixture(scope="module")
def mtls_server(certs):
    cert, key = certs["server"]
    p = LocdProcess(["--insecure-dev", "--ephemeral", "--tls-cert", cert, "--tls-key", key,
                     "--tls-client-ca", certs["client"][0]])
    p.start(tls=True, ca_file=cert, cert_file=certs["client"][0], key_file=certs["client"][1])
    yield p
    p.stop()


def test_tls_with_the_servers_ca_works_and_plaintext_does_not(tls_server, certs):
    with locd.Client(tls_server.address, tls=True, ca_file=certs["server"][0], timeout=5) as c:
        assert c.create_tenant("tls-a") == "tenants/tls-a"
        with pytest.raises(locd.Error) as e:   # the server's own answer, over TLS
            c.create_tenant("tls-a")
        assert e.value.code == "ALREADY_EXISTS"
    with locd.Client(tls_server.address, timeout=2) as plain:
        with pytest.raises(locd.Error) as e:
            plain.create_tenant("tls-b")
        assert e.value.code == "UNAVAILABLE"


def test_tls_refuses_a_server_certificate_it_does_not_trust(tls_server, certs):
    with locd.Client(tls_server.address, tls=True, ca_file=certs["other"][0], timeout=2) as c:
        with pytest.raises(locd.Error) as e:
            c.create_tenant("tls-c")
        assert e.value.code == "UNAVAILABLE"


def test_mutual_tls_needs_the_client_certificate(mtls_server, certs):
    ca = certs["server"][0]
    with locd.Client(mtls_server.address, ca_file=ca, cert_file=certs["client"][0],
                     key_file=certs["client"][1], timeout=5) as c:   # cert_file implies tls
        assert c.create_tenant("mtls-a") == "tenants/mtls-a"
    # No client certificate, or one the server's --tls-client-ca did not sign: the handshake fails.
    for kwargs in ({}, {"cert_file": certs["other"][0], "key_file": certs["other"][1]}):
        with locd.Client(mtls_server.address, tls=True, ca_file=ca, timeout=2, **kwargs) as c:
            with pytest.raises(locd.Error) as e:
                c.create_tenant("mtls-b")
            assert e.value.code == "UNAVAILABLE", kwargs


def test_bad_tls_arguments_are_clear_errors(certs):
    cert, key = certs["client"]
    with pytest.raises(locd.Error, match="cert_file and key_file go together"):
        locd.Client("127.0.0.1:1", cert_file=cert)
    with pytest.raises(locd.Error, match="ca_file needs tls=True"):
        locd.Client("127.0.0.1:1", ca_file=cert)
    with pytest.raises(locd.Error, match=r"key_file '.*client\.pem': no PEM PRIVATE KEY"):
        locd.Client("127.0.0.1:1", cert_file=cert, key_file=cert)
    with pytest.raises(locd.Error, match="cannot read it"):
        locd.Client("127.0.0.1:1", tls=True, ca_file=os.path.join(certs["dir"], "missing.pem"))

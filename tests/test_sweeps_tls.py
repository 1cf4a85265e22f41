"""A cluster by address is part of the sweep's trust (its workers' results are unpickled here): TLS with both
sides' certificates signed by one authority, or plain tcp:// only where the user states the cluster trusted."""

import datetime
import ipaddress
import os
import socket
import subprocess
import sys
import time

import pytest
from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import NameOID

from moldosc.cli import main
from moldosc.config import load_preset
from moldosc.errors import ConfigError
from moldosc.sweeps import space_of, sweep
from moldosc.sweeps.cluster import RemoteCluster

PLANT = load_preset("nucor-testbed")
GRID = ["beam.mold_mass=-10%:+10%:2"]


def _name(text: str) -> x509.Name:
    return x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, text)])


def _authority(name: str):
    key = ec.generate_private_key(ec.SECP256R1())
    now = datetime.datetime.now(datetime.UTC)
    cert = (x509.CertificateBuilder().subject_name(_name(name)).issuer_name(_name(name)).public_key(key.public_key())
            .serial_number(x509.random_serial_number()).not_valid_before(now - datetime.timedelta(minutes=5))
            .not_valid_after(now + datetime.timedelta(days=1))
            .add_extension(x509.BasicConstraints(ca=True, path_length=None), critical=True)
            .sign(key, hashes.SHA256()))
    return key, cert


def _issue(folder, authority, name: str, files=("cert.pem", "key.pem")) -> None:
    ca_key, ca_cert = authority
    key = ec.generate_private_key(ec.SECP256R1())
    now = datetime.datetime.now(datetime.UTC)
    cert = (x509.CertificateBuilder().subject_name(_name(name)).issuer_name(ca_cert.subject)
            .public_key(key.public_key()).serial_number(x509.random_serial_number())
            .not_valid_before(now - datetime.timedelta(minutes=5)).not_valid_after(now + datetime.timedelta(days=1))
            .add_extension(x509.SubjectAlternativeName([x509.DNSName("localhost"),
                                                        x509.IPAddress(ipaddress.ip_address("127.0.0.1"))]),
                           critical=False)
            .sign(ca_key, hashes.SHA256()))
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "ca.pem").write_bytes(ca_cert.public_bytes(serialization.Encoding.PEM))
    (folder / files[0]).write_bytes(cert.public_bytes(serialization.Encoding.PEM))
    key_path = folder / files[1]
    key_path.write_bytes(key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                                           serialization.NoEncryption()))
    os.chmod(key_path, 0o600)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def tls_cluster(tmp_path_factory):
    """A `dask scheduler` and one `dask worker` over TLS, both with certificates of one test authority."""
    root = tmp_path_factory.mktemp("tls")
    authority = _authority("moldosc test cluster CA")
    for member in ("scheduler", "worker", "client"):
        _issue(root / member, authority, member)
    _issue(root / "stranger", _authority("another CA"), "stranger")
    port = _free_port()
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    logs = open(root / "cluster.log", "w")  # noqa: SIM115 (closed below)

    def tls_flags(member: str) -> list[str]:
        folder = root / member
        return ["--tls-ca-file", str(folder / "ca.pem"), "--tls-cert", str(folder / "cert.pem"),
                "--tls-key", str(folder / "key.pem")]

    address = f"tls://127.0.0.1:{port}"
    processes = [subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_scheduler", "--host", "127.0.0.1",
                                   "--port", str(port), "--protocol", "tls", "--no-dashboard", *tls_flags("scheduler")],
                                  stdout=logs, stderr=logs, env=env)]
    processes.append(subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_worker", address, "--nthreads", "1",
                                       "--no-nanny", "--no-dashboard", "--host", "127.0.0.1", *tls_flags("worker")],
                                      stdout=logs, stderr=logs, env=env))
    from distributed import Client
    from distributed.security import Security

    security = Security(tls_ca_file=str(root / "client/ca.pem"), tls_client_cert=str(root / "client/cert.pem"),
                        tls_client_key=str(root / "client/key.pem"), require_encryption=True)
    deadline = time.monotonic() + 60
    while True:
        try:
            with Client(address, timeout=5, security=security) as client:
                if client.scheduler_info()["workers"]:
                    break
        except OSError:
            pass
        assert time.monotonic() < deadline, (root / "cluster.log").read_text()
        time.sleep(0.5)
    try:
        yield address, root
    finally:
        for p in processes:
            p.kill()
            p.wait()
        logs.close()


def _sweep(scheduler):
    return sweep(PLANT, space_of(PLANT, grids=GRID), metrics=["resonance"], scheduler=scheduler)


def test_a_tls_cluster_with_the_authority_s_certificates_runs_the_sweep(tls_cluster):
    address, root = tls_cluster
    remote = _sweep(RemoteCluster(address, tls_dir=root / "client"))
    serial = _sweep("serial")
    assert remote.engine == f"the cluster at {address}"
    assert remote.frame()["resonance_hz"].tolist() == serial.frame()["resonance_hz"].tolist()


def test_a_client_the_cluster_s_authority_did_not_sign_gets_no_session(tls_cluster):
    address, root = tls_cluster
    with pytest.raises(ConfigError, match="not a Dask scheduler that answers.*over TLS"):
        _sweep(RemoteCluster(address, tls_dir=root / "stranger"))


def test_a_plain_or_unauthenticated_cluster_is_refused_before_connecting(tls_cluster, tmp_path, capsys):
    address, root = tls_cluster
    plain = address.replace("tls://", "tcp://")
    with pytest.raises(ConfigError, match="authenticates nobody.*--trusted-cluster"):
        _sweep(plain)  # an address alone, as the API takes it: the same rule
    with pytest.raises(ConfigError, match="needs the certificates: give --tls-dir"):
        _sweep(address)
    with pytest.raises(ConfigError, match="TLS is the tls:// scheme"):
        _sweep(RemoteCluster(plain, tls_dir=root / "client"))
    with pytest.raises(ConfigError, match="applies to a plain tcp:// scheduler"):
        _sweep(RemoteCluster(address, tls_dir=root / "client", trusted=True))
    exposed = tmp_path / "exposed"
    exposed.mkdir()
    for name in ("ca.pem", "cert.pem", "key.pem"):
        (exposed / name).write_bytes((root / "client" / name).read_bytes())
    os.chmod(exposed / "key.pem", 0o644)
    with pytest.raises(ConfigError, match="key.pem is readable by others .mode 644"):
        _sweep(RemoteCluster(address, tls_dir=exposed))
    os.chmod(exposed / "key.pem", 0o600)
    (exposed / "cert.pem").write_bytes((root / "stranger" / "cert.pem").read_bytes())  # not key.pem's certificate
    with pytest.raises(ConfigError, match="certificates do not load"):
        _sweep(RemoteCluster(address, tls_dir=exposed))
    (exposed / "ca.pem").unlink()
    with pytest.raises(ConfigError, match="no ca.pem"):
        _sweep(RemoteCluster(address, tls_dir=exposed))
    # The command line: one line each, exit 2.
    for argv, words in ((["--scheduler", plain], "--trusted-cluster"),
                        (["--scheduler", "serial", "--tls-dir", str(root / "client")], "--tls-dir applies to")):
        assert main(["sweep", "nucor-testbed", "--grid", GRID[0], "--metric", "resonance", "--out",
                     str(tmp_path / "s.parquet"), *argv]) == 2
        err = capsys.readouterr().err
        assert words in err and len(err.strip().splitlines()) == 1
    assert main(["sweep", "nucor-testbed", "--grid", GRID[0], "--metric", "resonance", "--scheduler", address,
                 "--tls-dir", str(root / "client"), "--out", str(tmp_path / "s.parquet")]) == 0
    assert not list(tmp_path.glob("*.parts"))

"""The OPC UA server's PKI folder: which client certificates it accepts (OPC UA Part 4 §6.1.3).

Before, any certificate was accepted: expired, not yet valid, for another
application URI, without clientAuth or digitalSignature, with a 1024-bit key,
and unknown ones. Each is refused here with its status code; an unknown one
is kept in rejected/ until an operator trusts it; a CA's CRL revokes.
"""

from __future__ import annotations

import datetime

import pytest
from cryptography import x509
from cryptography.hazmat.primitives import hashes
from cryptography.hazmat.primitives.asymmetric import rsa
from cryptography.hazmat.primitives.serialization import Encoding
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

from moldosc.cli import main
from moldosc.errors import ConfigError
from moldosc.serve.pki import CertificateRefused, PkiFolder, thumbprint

URI = "urn:plant:plc-7"
NOW = datetime.datetime(2026, 12, 15, 12, 0, tzinfo=datetime.UTC)
DAY = datetime.timedelta(days=1)

_KEYS: dict[int, rsa.RSAPrivateKey] = {}


def _key(bits: int = 2048) -> rsa.RSAPrivateKey:
    if bits not in _KEYS:  # RSA generation is slow: one key of each size serves every certificate
        _KEYS[bits] = rsa.generate_private_key(public_exponent=65537, key_size=bits)
    return _KEYS[bits]


def certificate(name="plc-7", *, uri=URI, bits=2048, start=NOW - DAY, end=NOW + 365 * DAY, ca=False,
                usage=("digital_signature", "content_commitment", "key_encipherment", "data_encipherment"),
                eku=(ExtendedKeyUsageOID.CLIENT_AUTH,), issuer=None, serial=None, key=None):
    """A certificate as a plant's CA or a client would make it; ``issuer`` = (certificate, key) or self-signed."""
    key = key or _key(bits)
    subject = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, name)])
    fields = {f: f in usage for f in ("digital_signature", "content_commitment", "key_encipherment",
                                       "data_encipherment", "key_agreement", "key_cert_sign", "crl_sign")}
    if ca:
        fields |= {"key_cert_sign": True, "crl_sign": True}
    builder = (x509.CertificateBuilder().subject_name(subject)
               .issuer_name(issuer[0].subject if issuer else subject).public_key(key.public_key())
               .serial_number(serial or x509.random_serial_number()).not_valid_before(start).not_valid_after(end)
               .add_extension(x509.BasicConstraints(ca=ca, path_length=None), critical=True)
               .add_extension(x509.KeyUsage(**fields, encipher_only=False, decipher_only=False), critical=True))
    if uri is not None:
        builder = builder.add_extension(x509.SubjectAlternativeName([x509.UniformResourceIdentifier(uri)]),
                                        critical=False)
    if eku:
        builder = builder.add_extension(x509.ExtendedKeyUsage(list(eku)), critical=False)
    return builder.sign(issuer[1] if issuer else key, hashes.SHA256()), key


def der(cert) -> bytes:
    return cert.public_bytes(Encoding.DER)


@pytest.fixture
def pki(tmp_path):
    folder = PkiFolder(tmp_path / "server")
    folder.create()
    return folder


def trusted(pki, cert):
    path = pki.root / "trusted/certs" / f"{thumbprint(cert)}.der"
    path.write_bytes(der(cert))


def refused(pki, cert, status, uri=URI):
    with pytest.raises(CertificateRefused) as caught:
        pki.check(der(cert), uri, NOW)
    assert caught.value.status == status, caught.value
    return caught.value.reason


def test_an_unknown_certificate_is_kept_for_an_operator_and_refused_until_trusted(pki, tmp_path, capsys):
    cert, _ = certificate()
    reason = refused(pki, cert, "BadCertificateUntrusted")
    kept = pki.root / "rejected/certs" / f"{thumbprint(cert)}.der"
    assert kept.read_bytes() == der(cert) and "pki/rejected/certs" in reason
    # `moldosc opcua certs` shows it; `moldosc opcua trust THUMBPRINT-START` moves it to trusted/.
    assert main(["opcua", "certs", "--cert-dir", str(tmp_path / "server")]) == 0
    listing = capsys.readouterr().out
    assert "rejected" in listing and thumbprint(cert)[:16] in listing and URI in listing
    assert main(["opcua", "trust", thumbprint(cert)[:12], "--cert-dir", str(tmp_path / "server")]) == 0
    assert not kept.exists() and (pki.root / "trusted/certs" / kept.name).exists()
    pki.check(der(cert), URI, NOW)


@pytest.mark.parametrize("change, status, words", [
    ({"end": NOW - DAY, "start": NOW - 2 * DAY}, "BadCertificateTimeInvalid", "not now"),
    ({"start": NOW + DAY}, "BadCertificateTimeInvalid", "not now"),
    ({"uri": "urn:someone:else"}, "BadCertificateUriInvalid", "urn:someone:else"),
    ({"uri": None}, "BadCertificateUriInvalid", "no URI"),
    ({"eku": (ExtendedKeyUsageOID.SERVER_AUTH,)}, "BadCertificateUseNotAllowed", "clientAuth"),
    ({"usage": ("key_encipherment", "data_encipherment", "content_commitment")}, "BadCertificateUseNotAllowed",
     "digital_signature"),
    ({"bits": 1024}, "BadCertificatePolicyCheckFailed", "1024-bit"),
])
def test_a_trusted_certificate_is_still_checked_in_full(pki, change, status, words):
    cert, _ = certificate(**change)
    trusted(pki, cert)
    assert words in refused(pki, cert, status)


def test_a_certificate_signed_by_someone_else_is_not_its_own_even_when_its_bytes_are_listed(pki):
    """A "self-signed" certificate whose signature is not its key's: trusting its bytes does not make it
    valid (a forged copy of a trusted client's names)."""
    cert, _ = certificate(key=_key(2048))
    forged, _ = certificate(issuer=(cert, rsa.generate_private_key(public_exponent=65537, key_size=2048)))
    trusted(pki, forged)
    refused(pki, forged, "BadCertificateUntrusted")


def test_a_plants_ca_trusts_its_clients_and_its_crl_revokes_one(pki):
    ca, ca_key = certificate("plant CA", uri=None, eku=(), ca=True, key=_key(3072))
    trusted(pki, ca)
    good, _ = certificate("plc-7", issuer=(ca, ca_key))
    bad, _ = certificate("plc-8", issuer=(ca, ca_key), serial=4242)
    pki.check(der(good), URI, NOW)
    pki.check(der(bad), URI, NOW)
    crl = (x509.CertificateRevocationListBuilder().issuer_name(ca.subject).last_update(NOW - DAY)
           .next_update(NOW + 30 * DAY)
           .add_revoked_certificate(x509.RevokedCertificateBuilder().serial_number(4242)
                                    .revocation_date(NOW - DAY).build())
           .sign(ca_key, hashes.SHA256()))
    (pki.root / "trusted/crl/plant.crl.der").write_bytes(crl.public_bytes(Encoding.DER))
    assert "revoked" in refused(pki, bad, "BadCertificateRevoked")
    pki.check(der(good), URI, NOW)
    # A client of another CA is unknown; a CA certificate only in issuers/ is a link, not a trust anchor.
    other_ca, other_key = certificate("other CA", uri=None, eku=(), ca=True, key=_key(3072))
    (pki.root / "issuers/certs/other.der").write_bytes(der(other_ca))
    stranger, _ = certificate("plc-9", issuer=(other_ca, other_key))
    refused(pki, stranger, "BadCertificateUntrusted")


def test_trust_refuses_what_is_not_a_certificate(pki, tmp_path):
    junk = tmp_path / "junk.der"
    junk.write_bytes(b"\x30\x03\x02\x01\x00")
    with pytest.raises(ConfigError, match="not a readable DER or PEM certificate"):
        pki.trust(str(junk))
    with pytest.raises(ConfigError, match="neither a file nor the start of the thumbprint of one rejected"):
        pki.trust("abcdef")
    refused(pki, certificate()[0], "BadCertificateUntrusted")
    cert = certificate()[0]
    pem = tmp_path / "client.pem"
    pem.write_bytes(cert.public_bytes(Encoding.PEM))
    pki.trust(str(pem))
    pki.check(der(cert), URI, NOW)


def test_the_trust_commands_refuse_a_missing_store_and_an_empty_certificate(tmp_path, capsys):
    # A mistyped --cert-dir was listed as an empty trust store (exit 0); `trust ''` read as the folder '.'.
    missing = str(tmp_path / "nope")
    for argv, words in ((["opcua", "certs", "--cert-dir", missing], "no such folder"),
                        (["opcua", "trust", "00ff", "--cert-dir", missing], "no such folder"),
                        (["opcua", "trust", "", "--cert-dir", str(tmp_path)], "certificate = '': empty"),
                        (["opcua", "trust", str(tmp_path), "--cert-dir", str(tmp_path)],
                         "a folder, not a certificate")):
        assert main(argv) == 2, argv
        err = capsys.readouterr().err
        assert words in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "nope").exists() and not (tmp_path / "pki").exists()
    assert main(["opcua", "certs", "--cert-dir", str(tmp_path)]) == 0  # an existing folder without certificates
    assert "no certificates in" in capsys.readouterr().out

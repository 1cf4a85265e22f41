"""Which client certificates the OPC UA server accepts (OPC UA Part 4 §6.1.3, Part 12 §F.1: the PKI folder).

Under ``--cert-dir``/``pki``::

    trusted/certs/   certificates trusted: a client's own, or a CA that issues clients' certificates
    trusted/crl/     revocation lists of the trusted CAs
    issuers/certs/   intermediate CAs, trusted only as links of a chain to a trusted one
    issuers/crl/     their revocation lists
    rejected/certs/  certificates refused as unknown, kept for an operator to inspect and trust

A client's certificate is checked at CreateSession, before anything else it
may do, in the order of Part 4 Table 106: it is readable, its signature
verifies (by its own key when self-signed, else by its issuer's), its
chain ends in ``trusted/``, the time lies in its validity, its subject
alternative name holds the client's ApplicationUri, its key usage allows
digitalSignature, nonRepudiation, keyEncipherment and dataEncipherment, an
extended key usage (if any) allows clientAuth, its RSA key has at least
:data:`MIN_RSA_BITS` bits, and no CRL of its issuers lists it. An unknown
certificate is copied to ``rejected/`` and refused until an operator trusts it
(``moldosc opcua trust``). The folders are read at each check, so a change
takes effect at the client's next attempt.
"""

from __future__ import annotations

import dataclasses
import datetime
import hashlib
import os
import tempfile
from pathlib import Path

from moldosc.errors import ConfigError

__all__ = ["MIN_RSA_BITS", "CertificateRefused", "CertificateSummary", "PkiFolder"]

#: Smallest RSA key accepted: Basic256Sha256 requires 2048 to 4096 bits (Part 7, SecurityPolicy).
MIN_RSA_BITS = 2048

#: Longest chain followed from a client's certificate to a trusted one.
MAX_CHAIN = 6

#: Largest certificate or CRL file read (a certificate is a few kB; a CRL of a plant's CA little more).
MAX_FILE_BYTES = 1 << 20

_SUBFOLDERS = ("trusted/certs", "trusted/crl", "issuers/certs", "issuers/crl", "rejected/certs")


class CertificateRefused(Exception):
    """A client certificate refused: the OPC UA status code's name and the reason in words."""

    def __init__(self, status: str, reason: str):
        super().__init__(f"{status}: {reason}")
        self.status, self.reason = status, reason


@dataclasses.dataclass(frozen=True)
class CertificateSummary:
    """What ``moldosc opcua certs`` shows of a certificate."""

    folder: str
    thumbprint: str
    subject: str
    uri: str | None
    not_before: datetime.datetime
    not_after: datetime.datetime
    file: Path


def _load_certificate(data: bytes):
    from cryptography import x509

    try:
        return x509.load_der_x509_certificate(data)
    except ValueError:
        return x509.load_pem_x509_certificate(data)


def _load_crl(data: bytes):
    from cryptography import x509

    try:
        return x509.load_der_x509_crl(data)
    except ValueError:
        return x509.load_pem_x509_crl(data)


def thumbprint(certificate) -> str:
    """SHA-256 of the certificate's DER encoding, hex: how files and messages name it."""
    from cryptography.hazmat.primitives.serialization import Encoding

    return hashlib.sha256(certificate.public_bytes(Encoding.DER)).hexdigest()


def _uris(certificate) -> list[str]:
    from cryptography import x509

    try:
        san = certificate.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    except x509.ExtensionNotFound:
        return []
    return san.get_values_for_type(x509.UniformResourceIdentifier)


def _issued_by(certificate, issuer) -> bool:
    """Whether ``issuer``'s key signed ``certificate`` (and names match)."""
    try:
        certificate.verify_directly_issued_by(issuer)
    except Exception:  # noqa: BLE001 - InvalidSignature, or ValueError/TypeError for names or key types that differ
        return False
    return True


class PkiFolder:
    """The PKI folder under a certificate folder: checks client certificates and keeps the folders."""

    def __init__(self, cert_dir: str | os.PathLike):
        self.root = Path(cert_dir) / "pki"

    @classmethod
    def of_server(cls, cert_dir: str | os.PathLike) -> PkiFolder:
        """The trust store of a server's ``--cert-dir``, which must exist: a mistyped folder is refused, never
        listed as an empty store nor given a trust the server never reads."""
        folder = Path(cert_dir)
        if not folder.is_dir():
            what = "not a folder" if folder.exists() else "no such folder"
            raise ConfigError(f"cert_dir = {str(folder)!r}: {what}; give the server's --cert-dir (it is made at the "
                              "server's first start, default .moldosc-opcua)", key="cert_dir")
        return cls(folder)

    def create(self) -> None:
        """Make the folders (owner only) if missing."""
        for sub in _SUBFOLDERS:
            (self.root / sub).mkdir(mode=0o700, parents=True, exist_ok=True)

    def _read(self, sub: str, load) -> list:
        """Every certificate (or CRL) in ``sub`` that reads; one that does not is left out (and logged by the
        caller's refusal if it mattered)."""
        found: list = []
        folder = self.root / sub
        if not folder.is_dir():
            return found
        for path in sorted(folder.iterdir()):
            try:
                if not path.is_file() or path.stat().st_size > MAX_FILE_BYTES:
                    continue
                found.append(load(path.read_bytes()))
            except (OSError, ValueError):
                continue
        return found

    def check(self, data: bytes, application_uri: str | None, now: datetime.datetime | None = None) -> None:
        """Accept the client certificate ``data`` (DER) of the application ``application_uri``, or raise
        :class:`CertificateRefused` (an unknown one is kept in ``rejected/`` first)."""
        from cryptography import x509
        from cryptography.hazmat.primitives.asymmetric import rsa

        now = now or datetime.datetime.now(datetime.UTC)
        try:
            certificate = x509.load_der_x509_certificate(data)
        except ValueError:
            raise CertificateRefused("BadCertificateInvalid", "not a DER X.509 certificate") from None
        trusted = self._read("trusted/certs", _load_certificate)
        issuers = self._read("issuers/certs", _load_certificate)
        chain = self._chain(certificate, trusted, issuers)
        if chain is None:
            self._reject(certificate)
            raise CertificateRefused("BadCertificateUntrusted", f"certificate {thumbprint(certificate)[:16]}… is "
                                     "not trusted; it is kept in pki/rejected/certs for an operator to trust "
                                     "(`moldosc opcua trust`)")
        for link in chain:
            if not link.not_valid_before_utc <= now <= link.not_valid_after_utc:
                which = ("the client's certificate" if link is certificate
                         else f"its issuer {link.subject.rfc4514_string()!r}")
                raise CertificateRefused("BadCertificateTimeInvalid", f"{which} is valid from "
                                         f"{link.not_valid_before_utc:%Y-%m-%d %H:%M} to "
                                         f"{link.not_valid_after_utc:%Y-%m-%d %H:%M} UTC, not now")
        uris = _uris(certificate)
        if application_uri is None or application_uri not in uris:
            raise CertificateRefused("BadCertificateUriInvalid", f"the certificate names {uris or 'no URI'}, the "
                                     f"client's ApplicationUri is {application_uri!r}")
        try:
            usage = certificate.extensions.get_extension_for_class(x509.KeyUsage).value
        except x509.ExtensionNotFound:
            raise CertificateRefused("BadCertificateUseNotAllowed", "it has no key usage extension") from None
        needed = ("digital_signature", "content_commitment", "key_encipherment", "data_encipherment")
        missing = [name for name in needed if not getattr(usage, name)]
        if missing:
            raise CertificateRefused("BadCertificateUseNotAllowed", f"its key usage lacks {', '.join(missing)}")
        try:
            extended = certificate.extensions.get_extension_for_class(x509.ExtendedKeyUsage).value
        except x509.ExtensionNotFound:
            extended = None
        if extended is not None and x509.ExtendedKeyUsageOID.CLIENT_AUTH not in extended:
            raise CertificateRefused("BadCertificateUseNotAllowed", "its extended key usage does not allow clientAuth")
        key = certificate.public_key()
        if not isinstance(key, rsa.RSAPublicKey) or key.key_size < MIN_RSA_BITS:
            size = f"a {key.key_size}-bit RSA key" if isinstance(key, rsa.RSAPublicKey) else "no RSA key"
            raise CertificateRefused("BadCertificatePolicyCheckFailed", f"it has {size}; Basic256Sha256 needs RSA of "
                                     f"at least {MIN_RSA_BITS} bits")
        revocations = self._read("trusted/crl", _load_crl) + self._read("issuers/crl", _load_crl)
        for child, issuer in zip(chain, chain[1:]):
            for crl in revocations:
                if crl.issuer == issuer.subject and crl.is_signature_valid(issuer.public_key()) \
                        and crl.get_revoked_certificate_by_serial_number(child.serial_number) is not None:
                    status = "BadCertificateRevoked" if child is certificate else "BadCertificateIssuerRevoked"
                    raise CertificateRefused(status, f"{child.subject.rfc4514_string()!r} is revoked by its "
                                             "issuer's CRL")

    def _chain(self, certificate, trusted: list, issuers: list) -> list | None:
        """The certificates from ``certificate`` to a trusted one, each signed by the next (a trusted
        self-signed certificate is its own chain), or None."""
        known = {thumbprint(c) for c in trusted}
        chain = [certificate]
        while len(chain) <= MAX_CHAIN:
            link = chain[-1]
            if thumbprint(link) in known:
                # Trusted as it is; a self-signed one must still be signed by its own key.
                if link.issuer == link.subject and not _issued_by(link, link):
                    return None
                return chain
            parent = next((c for c in trusted + issuers if c.subject == link.issuer and c is not link
                           and thumbprint(c) not in {thumbprint(x) for x in chain} and _issued_by(link, c)), None)
            if parent is None:
                return None
            chain.append(parent)
        return None

    def _reject(self, certificate) -> None:
        from cryptography.hazmat.primitives.serialization import Encoding

        folder = self.root / "rejected/certs"
        try:
            folder.mkdir(mode=0o700, parents=True, exist_ok=True)
            path = folder / f"{thumbprint(certificate)}.der"
            if not path.exists() and len(list(folder.iterdir())) < MAX_REJECTED:
                path.write_bytes(certificate.public_bytes(Encoding.DER))
        except OSError:
            pass  # the refusal stands; keeping a copy is a courtesy

    def trust(self, source: str) -> CertificateSummary:
        """Trust a certificate: a file (DER or PEM), or a thumbprint (or its start) of one in ``rejected/``.

        Raises
        ------
        ConfigError
            A file that is not a certificate, a thumbprint that names none or several.
        """
        from cryptography.hazmat.primitives.serialization import Encoding

        if not source.strip():
            raise ConfigError(f"certificate = {source!r}: empty; give a DER or PEM file, or the start of a rejected "
                              "certificate's thumbprint (`moldosc opcua certs` lists them)", key="certificate")
        path = Path(source)
        if path.is_dir():
            raise ConfigError(f"certificate = {source!r}: a folder, not a certificate file (DER or PEM)",
                              key="certificate")
        if not path.exists():
            rejected = [p for p in (self.root / "rejected/certs").glob("*.der") if p.stem.startswith(source.lower())]
            if len(rejected) != 1:
                raise ConfigError(f"certificate = {source!r}: neither a file nor the start of the thumbprint of one "
                                  f"rejected certificate ({len(rejected)} match; `moldosc opcua certs` lists them)",
                                  key="certificate")
            path = rejected[0]
        try:
            if path.stat().st_size > MAX_FILE_BYTES:
                raise ValueError("too large")
            certificate = _load_certificate(path.read_bytes())
        except (OSError, ValueError):
            raise ConfigError(f"certificate = {str(path)!r}: not a readable DER or PEM certificate",
                              key="certificate") from None
        self.create()
        name = f"{thumbprint(certificate)}.der"
        target = self.root / "trusted/certs" / name
        fd, temporary = tempfile.mkstemp(dir=target.parent, prefix=".trusting-")
        with os.fdopen(fd, "wb") as f:
            f.write(certificate.public_bytes(Encoding.DER))
        os.replace(temporary, target)
        with_rejected = self.root / "rejected/certs" / name
        if with_rejected.exists():
            with_rejected.unlink()
        return self._summary("trusted", target, certificate)

    def summaries(self) -> list[CertificateSummary]:
        """Every certificate in ``trusted/``, ``issuers/`` and ``rejected/``."""
        out = []
        for folder in ("trusted", "issuers", "rejected"):
            directory = self.root / folder / "certs"
            if not directory.is_dir():
                continue
            for path in sorted(directory.iterdir()):
                try:
                    certificate = _load_certificate(path.read_bytes())
                except (OSError, ValueError):
                    continue
                out.append(self._summary(folder, path, certificate))
        return out

    @staticmethod
    def _summary(folder: str, path: Path, certificate) -> CertificateSummary:
        uris = _uris(certificate)
        return CertificateSummary(folder, thumbprint(certificate), certificate.subject.rfc4514_string(),
                                  uris[0] if uris else None, certificate.not_valid_before_utc,
                                  certificate.not_valid_after_utc, path)


#: Rejected certificates kept at most (a client that presents a new one each time must not fill the disk).
MAX_REJECTED = 1000

"""Where a sweep's batches run: an embedded Dask ``LocalCluster``, an existing
cluster at a scheduler's address, a user's own ``Client``, or this process.

Batches are submitted once each and collected as they finish; a batch the
cluster could not compute (its worker died more often than the scheduler's
``distributed.scheduler.allowed-failures``, an error while unpacking it)
comes back as one ``failed`` row per sample with the reason, so no sample is
ever lost. A worker that dies mid-sweep has its batches re-run elsewhere by
the scheduler itself.
"""

from __future__ import annotations

import collections
import contextlib
import dataclasses
import functools
import hashlib
import logging
import math
import os
import re
import socket
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

from moldosc import _core
from moldosc.errors import ConfigError
from moldosc.limits import work_log

__all__ = ["TLS_FILES", "Engine", "RemoteCluster", "batch_size", "open_engine"]

#: Wall time one batch should take: long against Dask's few milliseconds per task (under 1 % of it), short
#: enough that an interrupted sweep loses little and the progress bar moves.
BATCH_SECONDS = 0.5
#: Batches per worker at least, so that a slow batch at the end does not leave the others idle for long.
BATCHES_PER_WORKER = 4
#: How long to wait for a scheduler that was named, and for its handshake after that.
CONNECT_TIMEOUT_S = 10.0
HANDSHAKE_GRACE_S = 5.0
SCHEDULER_ADDRESS = re.compile(r"(tcp|tls)://[A-Za-z0-9._\-\[\]:]+:\d{1,5}")

#: Batches on the cluster at a time per worker; seconds between looks at a cluster that computes nothing; how
#: long a cluster may have no workers before the sweep gives up on it.
IN_FLIGHT_PER_WORKER = 4
WAIT_SLICE_S = 2.0
WORKERLESS_S = 30.0
#: Run in each local worker process as it starts (its ``dask_setup``).
WORKER_SETUP = "moldosc.sweeps.worker"

Rows = list[dict[str, Any]]
BatchFunction = Callable[[str, Sequence[tuple[int, Sequence[float]]]], Rows]


def batch_size(samples: int, workers: int, seconds_per_sample: float) -> int:
    """Samples per batch: :data:`BATCH_SECONDS` of work, but at least :data:`BATCHES_PER_WORKER` batches per worker."""
    by_time = max(1, math.ceil(BATCH_SECONDS / max(seconds_per_sample, 1e-6)))
    by_balance = max(1, math.ceil(samples / (BATCHES_PER_WORKER * max(1, workers))))
    return min(by_time, by_balance)


class Engine:
    """Runs batches: through ``client`` (a ``distributed.Client``) or, without one, here, one after another."""

    def __init__(self, client: Any | None, description: str, dashboard: str | None):
        self.client = client
        self.description = description
        self.dashboard = dashboard

    def announce(self, what: str) -> None:
        """Say where the work goes and where to watch it (the command line shows it on stderr)."""
        watch = f"; dashboard {self.dashboard}" if self.dashboard else ""
        work_log.info("%s on %s%s", what, self.description, watch)

    @property
    def workers(self) -> int:
        if self.client is None:
            return 1
        return max(1, sum(w.get("nthreads", 1) for w in self.client.scheduler_info()["workers"].values()))

    def map(self, function: BatchFunction, spec_text: str, batches: Sequence[Sequence[tuple[int, Sequence[float]]]],
            failed_rows: Callable[[Sequence[tuple[int, Sequence[float]]], str], Rows]) -> Iterator[Rows]:
        """The rows of every batch, in the order they finish.

        At most :data:`IN_FLIGHT_PER_WORKER` batches per worker are on the cluster at a time (a million samples
        submitted at once held 1 GB here and took 40 s to cancel); a cluster left without workers for
        :data:`WORKERLESS_S` ends the map with a :class:`ConfigError` (the rows so far are the caller's).
        """
        if self.client is None:
            for batch in batches:
                yield function(spec_text, batch)
            return
        from distributed import wait

        fingerprint = code_fingerprint()
        waiting = collections.deque(batches)
        running: dict[Any, Sequence[tuple[int, Sequence[float]]]] = {}
        workerless_since: float | None = None
        try:
            while True:
                window = IN_FLIGHT_PER_WORKER * self.workers
                while waiting and len(running) < window:
                    batch = waiting.popleft()
                    running[self.client.submit(_same_code, fingerprint, function, spec_text, batch, pure=False)] = batch
                if not running:
                    return
                try:
                    done, _ = wait(list(running), timeout=WAIT_SLICE_S, return_when="FIRST_COMPLETED")
                except TimeoutError:  # nothing finished in the slice: time to look at the workers
                    done = set()
                for future in done:
                    batch = running.pop(future)
                    yield future.result() if future.status == "finished" else failed_rows(batch, _why(future))
                    future.release()
                if done or self.client.scheduler_info()["workers"]:
                    workerless_since = None
                elif workerless_since is None:
                    workerless_since = time.monotonic()
                elif time.monotonic() - workerless_since > WORKERLESS_S:
                    raise ConfigError(f"scheduler: the cluster has had no workers for {WORKERLESS_S:g} s; "
                                      f"{len(running)} batches wait; start workers and give the same command with "
                                      "--resume (the finished samples are kept)", key="scheduler")
        finally:
            # Interrupted: nothing keeps running for nobody.
            self.client.cancel(list(running))


def _why(future: Any) -> str:
    try:
        error = future.exception()
        reason = f"{type(error).__name__}: {error}"
    except Exception as exc:  # noqa: BLE001 (the reason itself could not be fetched)
        reason = f"{type(exc).__name__}: {exc}"
    return f"the cluster could not compute its batch ({reason})"


@functools.lru_cache(maxsize=1)
def code_fingerprint() -> str:
    """A digest of this moldosc: every Python file of the package and the core's extension, byte for byte.

    The core's version alone let a worker with edited Python code through (a tester's resonance 1 % off on
    every row that worker computed, beside rows of this process's code).
    """
    package = Path(__file__).resolve().parents[1]
    digest = hashlib.sha256()
    for path in sorted([*package.rglob("*.py"), *package.glob("_core*.so"), *package.glob("_core*.pyd")]):
        digest.update(str(path.relative_to(package)).encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()[:16]


def _fingerprint_there() -> str:
    """:func:`code_fingerprint` as a worker computes it (sent by name: the worker's own module answers)."""
    return code_fingerprint()


class DifferentCode(RuntimeError):
    """A worker's moldosc is not the client's."""


def _same_code(fingerprint: str, function: BatchFunction, spec_text: str, batch) -> Rows:
    """``function(spec_text, batch)`` on a worker whose moldosc is the client's (else its rows fail, saying so)."""
    if code_fingerprint() != fingerprint:
        raise DifferentCode(f"this worker's moldosc ({code_fingerprint()}) is not the client's ({fingerprint})")
    return function(spec_text, batch)


def _check_workers(client: Any, where: str) -> None:
    """The cluster's workers exist and run this moldosc, the same code byte for byte (a task pickled here names
    its functions by module; each batch checks it again, for workers that join later)."""
    info = client.scheduler_info()
    if not info.get("workers"):
        raise ConfigError(f"scheduler = {where!r}: the cluster has no workers; start some (dask worker {where})",
                          key="scheduler")
    try:
        prints = client.run(_fingerprint_there)
    except Exception as exc:  # noqa: BLE001 (whatever the workers answered)
        raise ConfigError(f"scheduler = {where!r}: its workers cannot run moldosc ({type(exc).__name__}: {exc}); "
                          "install the same moldosc in the workers' environment", key="scheduler") from None
    other = {w: v for w, v in prints.items() if v != code_fingerprint()}
    if other:
        worker, theirs = next(iter(other.items()))
        raise ConfigError(f"scheduler = {where!r}: worker {worker} runs other moldosc code (fingerprint {theirs}, "
                          f"this is {code_fingerprint()}, moldosc {_core.__version__}); a sweep's rows must come "
                          "from one code", key="scheduler")


def _dashboard(client: Any) -> str | None:
    """The dashboard's address where the scheduler runs one."""
    return client.dashboard_link if "dashboard" in client.scheduler_info().get("services", {}) else None


#: The files of a ``--tls-dir``: the cluster's certificate authority, and this client's certificate and key.
TLS_FILES = {"ca": "ca.pem", "cert": "cert.pem", "key": "key.pem"}


@dataclasses.dataclass(frozen=True)
class RemoteCluster:
    """A cluster's scheduler by address, and how this process may trust it.

    A sweep unpickles what the cluster's workers send back, and whoever runs a worker there runs code the
    scheduler hands it: a cluster is part of this process's trust. So a scheduler is reached over TLS
    (``tls://HOST:PORT``) with the certificates of ``tls_dir`` (:data:`TLS_FILES`: the cluster's authority, which
    signs every scheduler and worker, and this client's certificate and key), both sides authenticated; plain
    ``tcp://`` only where ``trusted`` states that every machine of that cluster is (docs/sweeps.md).
    """

    address: str
    tls_dir: str | os.PathLike | None = None
    trusted: bool = False


def _security(cluster: RemoteCluster) -> Any:
    """Dask's security object for ``cluster`` (None for a trusted plain one), its files checked first."""
    scheme = cluster.address.split("://", 1)[0]
    if scheme == "tcp":
        if cluster.tls_dir is not None:
            raise ConfigError(f"tls_dir with scheduler = {cluster.address!r}: TLS is the tls:// scheme; give "
                              f"tls://{cluster.address.split('://', 1)[1]}", key="tls_dir")
        if not cluster.trusted:
            raise ConfigError(f"scheduler = {cluster.address!r}: a plain tcp:// connection authenticates nobody, "
                              "and the sweep unpickles what that cluster's workers send (a worker there runs code "
                              "in this process); use tls://HOST:PORT with --tls-dir DIR (the cluster's CA, this "
                              "client's certificate and key), or --trusted-cluster to state that every machine of "
                              "that cluster is trusted", key="scheduler")
        return None
    if cluster.trusted:
        raise ConfigError("trusted_cluster applies to a plain tcp:// scheduler; a tls:// one is authenticated by "
                          "its certificates: leave it out", key="trusted_cluster")
    if cluster.tls_dir is None:
        raise ConfigError(f"scheduler = {cluster.address!r}: a TLS scheduler needs the certificates: give --tls-dir "
                          f"DIR holding {', '.join(TLS_FILES.values())}", key="tls_dir")
    folder = Path(cluster.tls_dir)
    if not folder.is_dir():
        raise ConfigError(f"tls_dir = {str(folder)!r}: not a folder (it must hold {', '.join(TLS_FILES.values())})",
                          key="tls_dir")
    paths = {role: folder / name for role, name in TLS_FILES.items()}
    for role, path in paths.items():
        if not path.is_file():
            raise ConfigError(f"tls_dir = {str(folder)!r}: no {path.name} (the {_TLS_ROLES[role]})", key="tls_dir")
    mode = paths["key"].stat().st_mode
    if mode & 0o077:
        raise ConfigError(f"tls_dir = {str(folder)!r}: key.pem is readable by others (mode {mode & 0o777:o}); a "
                          "private key is its owner's alone: chmod 600 it", key="tls_dir")
    from distributed.security import Security

    security = Security(tls_ca_file=str(paths["ca"]), tls_client_cert=str(paths["cert"]),
                        tls_client_key=str(paths["key"]), require_encryption=True)
    try:
        security.get_connection_args("client")  # loads and matches the files now, not inside the handshake
    except (OSError, ValueError) as exc:
        raise ConfigError(f"tls_dir = {str(folder)!r}: its certificates do not load ({exc}); they must be PEM, "
                          "key.pem the key of cert.pem", key="tls_dir") from None
    return security


_TLS_ROLES = {"ca": "certificate authority that signs the cluster's scheduler and workers",
              "cert": "certificate of this client, signed by that authority", "key": "private key of cert.pem"}


@contextlib.contextmanager
def open_engine(scheduler: str | RemoteCluster | Any = "local", workers: int | None = None) -> Iterator[Engine]:
    """The engine of ``scheduler``: ``"local"`` (an embedded ``LocalCluster`` of ``workers`` processes, one per core
    by default, closed afterwards), ``"serial"`` (this process), a :class:`RemoteCluster` or its address alone
    (``tls://HOST:PORT`` with certificates, ``tcp://`` only as trusted: see there; its cluster's workers,
    ``workers`` must be left out) or a ``distributed.Client`` (used as it is, left open: yours to trust)."""
    if workers is not None and not 1 <= workers <= 1024:
        raise ConfigError(f"workers = {workers}: 1 … 1024", key="workers")
    if scheduler == "serial":
        if workers not in (None, 1):
            raise ConfigError(f"workers = {workers} with scheduler = 'serial': a serial sweep is one process",
                              key="workers")
        yield Engine(None, "this process, serially", None)
        return
    if isinstance(scheduler, str) and scheduler != "local":
        scheduler = RemoteCluster(scheduler)
    if not isinstance(scheduler, (str, RemoteCluster)):
        if workers is not None:
            raise ConfigError("workers with a client of your own: its cluster decides its workers", key="workers")
        _check_workers(scheduler, str(getattr(scheduler, "scheduler", scheduler)))
        yield Engine(scheduler, f"the client's cluster at {scheduler.scheduler.address}", _dashboard(scheduler))
        return
    from distributed import Client, LocalCluster

    if scheduler == "local":
        count = workers or len(os.sched_getaffinity(0))
        with _quiet_dask():
            # Loopback only: the dashboard and the workers' ports are nobody else's business.
            cluster = LocalCluster(n_workers=count, threads_per_worker=1, processes=True, host="127.0.0.1",
                                   dashboard_address="127.0.0.1:0", silence_logs=logging.ERROR,
                                   preload=[WORKER_SETUP])
            client = Client(cluster)
        try:
            yield Engine(client, f"a local cluster of {count} worker process{'es' if count > 1 else ''}",
                         client.dashboard_link)
        finally:
            with _quiet_dask():
                client.close()
                cluster.close()
        return
    assert isinstance(scheduler, RemoteCluster)  # the local and serial engines returned above
    remote, scheduler = scheduler, scheduler.address
    if not SCHEDULER_ADDRESS.fullmatch(scheduler):
        raise ConfigError(f"scheduler = {scheduler!r}: local, serial or a scheduler's address tls://HOST:PORT "
                          "(tcp://HOST:PORT for a trusted cluster)", key="scheduler")
    security = _security(remote)
    if workers is not None:
        raise ConfigError(f"workers = {workers} with scheduler = {scheduler!r}: that cluster's workers are its own; "
                          "start more with dask worker", key="workers")
    host, _, port = scheduler.split("://", 1)[1].rpartition(":")
    if not 1 <= int(port) <= 65535:
        raise ConfigError(f"scheduler = {scheduler!r}: port {int(port)} is not a port (1 … 65535)", key="scheduler")
    try:
        # A plain connection first: a refused one fails at once, where the client would retry for its whole timeout.
        socket.create_connection((host.strip("[]"), int(port)), timeout=CONNECT_TIMEOUT_S).close()
    except OSError as exc:
        raise ConfigError(f"scheduler = {scheduler!r}: cannot reach it ({exc}); start one with `dask scheduler` or "
                          "leave --scheduler out for a local cluster", key="scheduler") from None
    client = _connect(Client, scheduler, security)
    try:
        _check_workers(client, scheduler)
        yield Engine(client, f"the cluster at {scheduler}", _dashboard(client))
    finally:
        with _quiet_dask():
            client.close()


def _connect(client_class: Any, address: str, security: Any = None) -> Any:
    """A client of the scheduler at ``address``, or a :class:`ConfigError` within :data:`CONNECT_TIMEOUT_S`.

    Something else listening there (a web server, anything that accepts and never answers as Dask does) held
    the client's handshake past its own timeout for minutes, or fed its decoder a frame it took for gigabytes;
    so the handshake runs aside, and whatever it raises or however long it takes, the answer is one line.
    """
    outcome: dict[str, Any] = {}

    def connect() -> None:
        try:
            with _quiet_dask():
                outcome["client"] = client_class(address, timeout=CONNECT_TIMEOUT_S, security=security)
        except BaseException as exc:  # noqa: BLE001 (reported below, in the caller's thread)
            outcome["error"] = exc

    worker = threading.Thread(target=connect, name="moldosc-dask-connect", daemon=True)
    worker.start()
    worker.join(CONNECT_TIMEOUT_S + HANDSHAKE_GRACE_S)
    if worker.is_alive() or "error" in outcome:
        error = outcome.get("error")
        why = (f"{type(error).__name__}: {error}" if error is not None
               else f"no answer within {CONNECT_TIMEOUT_S + HANDSHAKE_GRACE_S:g} s")
        tls = ("; over TLS, a scheduler whose certificate the authority of --tls-dir did not sign, or that refuses "
               "this client's, answers so too") if security is not None else ""
        raise ConfigError(f"scheduler = {address!r}: something listens there, but not a Dask scheduler that answers "
                          f"({why[:200]}); give the address `dask scheduler` printed{tls}", key="scheduler")
    return outcome["client"]


@contextlib.contextmanager
def _quiet_dask() -> Iterator[None]:
    """Dask's own start-up and shut-down chatter (ports, "closing") stays out of the command's output."""
    loggers = [logging.getLogger(name) for name in ("distributed", "tornado", "bokeh")]
    levels = [log.level for log in loggers]
    for log in loggers:
        log.setLevel(logging.ERROR)
    try:
        yield
    finally:
        for log, level in zip(loggers, levels):
            log.setLevel(level)

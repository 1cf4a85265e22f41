"""Set-up of the local cluster's worker processes (a Dask preload: ``dask_setup`` runs as each starts).

Ctrl-C at a terminal reaches the whole process group. A worker process that took it printed a traceback of
its interrupted event loop before the command's one line; the command alone takes it, cancels its tasks and
closes the cluster, which ends the workers. So the workers ignore SIGINT (SIGTERM, which the cluster uses to
stop them, stays theirs).
"""

from __future__ import annotations

import signal
import threading
from typing import Any

__all__ = ["dask_setup"]


def dask_setup(worker: Any) -> None:
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.SIG_IGN)

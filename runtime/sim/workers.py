"""What every worker process of a local pool does first (``sim --jobs``, ``sweep``, ``robustness``)."""
from __future__ import annotations

import os
import signal
import sys


def worker_init(parent_pid: int) -> None:
    """Pool initializer: ignore SIGINT, and die with the parent.

    Ctrl-C reaches the whole foreground process group: the parent alone decides
    what it means (stop every worker at once), and no worker prints a traceback
    of its own.  A parent ended by SIGTERM, SIGHUP or SIGKILL cannot stop its
    workers itself: Linux does it (``PR_SET_PDEATHSIG``), or they would run
    their current run to its end as orphans, printing into a closed pipe.
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if sys.platform.startswith("linux"):
        try:
            import ctypes

            ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL, 0, 0, 0)  # 1 = PR_SET_PDEATHSIG
            if os.getppid() != parent_pid:  # the parent died before the call
                os._exit(1)
        except (OSError, AttributeError):
            pass

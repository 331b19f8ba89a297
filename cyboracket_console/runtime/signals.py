"""SIGTERM handled like Ctrl-C: systemd and `docker stop` get the same safe stop, SONIC stop and finished recording."""
from __future__ import annotations

import contextlib
import logging
import signal
import threading

log = logging.getLogger(__name__)


class Terminated(KeyboardInterrupt):
    """Raised in the main thread by SIGTERM, so every ``except KeyboardInterrupt`` / ``finally`` path runs."""


def _on_sigterm(signum: int, frame: object) -> None:
    # A second SIGTERM while the shutdown runs would cut the safe stop short: ignore it (SIGKILL still works).
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    log.warning("SIGTERM received: safe stop and shutdown")
    raise Terminated(f"signal {signum}")


@contextlib.contextmanager
def terminate_like_interrupt():
    """While inside, SIGTERM raises ``Terminated`` (a KeyboardInterrupt) in the main thread; the previous
    handler is restored on exit. Outside the main thread (where Python allows no handler) it does nothing."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGTERM, _on_sigterm)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)

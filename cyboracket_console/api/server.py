"""Run the API with uvicorn on a background thread (console command, tests, screenshot script)."""
from __future__ import annotations

import logging
import threading
import time

log = logging.getLogger(__name__)


class ApiServer:
    """uvicorn serving `app` on host:port in a daemon thread; `start()` returns once it accepts connections."""

    def __init__(self, app, host: str, port: int) -> None:
        import uvicorn

        self.host, self.port = host, port
        self.server = uvicorn.Server(uvicorn.Config(app, host=host, port=port, log_level="warning"))
        self.thread = threading.Thread(target=self.server.run, name="cyboracket-api", daemon=True)

    def start(self, timeout_s: float = 10.0) -> ApiServer:
        self.thread.start()
        deadline = time.monotonic() + timeout_s
        while not self.server.started:
            if not self.thread.is_alive() or time.monotonic() > deadline:
                raise RuntimeError(f"API server did not start on {self.host}:{self.port}")
            time.sleep(0.02)
        return self

    @property
    def alive(self) -> bool:
        return self.thread.is_alive()

    def stop(self, timeout_s: float = 5.0) -> None:
        self.server.should_exit = True
        self.thread.join(timeout_s)

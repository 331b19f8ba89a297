"""The HTTP/WebSocket API: control, parameters, state, sessions and live telemetry over the runtime's queue."""
from cyboracket_console.api.app import create_app
from cyboracket_console.api.config import ApiConfig

__all__ = ["ApiConfig", "create_app"]

"""Port checks before the console starts anything: a second console must fail at once, not after 23 s."""
from __future__ import annotations

import errno
import socket
from collections.abc import Mapping


class PortCheckError(OSError):
    """A port the console needs cannot be bound; the message names it (and a free alternative)."""


def _bind_probe(host: str, port: int) -> OSError | None:
    """Try to bind host:port the way the servers do (SO_REUSEADDR, as uvicorn and viser's server set it);
    None when it binds. A port in TIME_WAIT binds; one with a listener does not."""
    try:
        infos = socket.getaddrinfo(host or None, port, type=socket.SOCK_STREAM, flags=socket.AI_PASSIVE)
    except socket.gaierror as exc:
        return OSError(errno.EADDRNOTAVAIL, f"cannot resolve host {host!r}: {exc.strerror}")
    family, socktype, proto, _, address = infos[0]
    with socket.socket(family, socktype, proto) as sock:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            sock.bind(address)
        except OSError as exc:
            return exc
    return None


def port_is_free(host: str, port: int) -> bool:
    """True when a server could listen on host:port now."""
    return _bind_probe(host, port) is None


def check_ports_free(ports: Mapping[str, tuple[str, int]], *, search: int = 20) -> None:
    """Raise PortCheckError unless every named (host, port) can be bound, before anything is started.

    ports: what each port is for (e.g. "--port (3D console)") -> (bind host, port) [-]
    search: how many following port numbers to try when suggesting a free set [-]

    The message is one line: which port is taken, and the same offset applied to all ports that
    would be free (e.g. "--port 8081 --api-port 8001"), so the operator can copy it.
    """
    wanted = list(ports.items())
    for name, (_, port) in wanted:
        if not 1 <= port <= 65535:
            raise PortCheckError(errno.EINVAL, f"{name}: port {port} outside 1-65535")
    numbers = [port for _, (_, port) in wanted]
    if len(set(numbers)) != len(numbers):
        raise PortCheckError(errno.EINVAL, "the ports must differ: " + ", ".join(f"{n} {p}" for n, (_, p) in wanted))
    busy = []
    for name, (host, port) in wanted:
        error = _bind_probe(host, port)
        if error is not None:
            reason = "in use (is another console running?)" if error.errno == errno.EADDRINUSE else (error.strerror or str(error))
            busy.append(f"{name} {port} on {host}: {reason}")
    if not busy:
        return
    message = "; ".join(busy)
    for offset in range(1, search + 1):
        shifted = [(name, host, port + offset) for name, (host, port) in wanted]
        if all(p <= 65535 and port_is_free(h, p) for _, h, p in shifted):
            message += "; free instead: " + " ".join(f"{name.split()[0]} {p}" for name, _, p in shifted)
            break
    raise PortCheckError(errno.EADDRINUSE, message)

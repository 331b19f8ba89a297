"""A second console on the same machine: the busy port is found before anything starts."""
import socket
import threading

import pytest

from cyboracket_console.cli import main
from cyboracket_console.net import PortCheckError, check_ports_free, port_is_free


@pytest.fixture
def listener():
    """A socket listening on a free loopback port, as a running console's server would."""
    sock = socket.socket()
    sock.bind(("127.0.0.1", 0))
    sock.listen()
    yield sock.getsockname()[1]
    sock.close()


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_a_listening_port_is_busy_and_a_closed_one_free(listener):
    assert not port_is_free("127.0.0.1", listener)
    assert not port_is_free("0.0.0.0", listener)  # the wildcard overlaps the loopback listener
    assert port_is_free("127.0.0.1", _free_port())


def test_check_names_the_busy_port_and_suggests_a_free_pair(listener):
    free = _free_port()
    with pytest.raises(PortCheckError) as exc:
        check_ports_free({"--port (3D console)": ("127.0.0.1", listener), "--api-port (API)": ("127.0.0.1", free)})
    message = exc.value.strerror
    assert f"--port (3D console) {listener} on 127.0.0.1: in use" in message and str(free) not in message.split(";")[0]
    assert "\n" not in message
    # The suggestion shifts both ports by the same offset, and both are really free.
    suggestion = message.split("free instead: ")[1].split()
    port, api_port = int(suggestion[1]), int(suggestion[3])
    assert suggestion[0] == "--port" and suggestion[2] == "--api-port" and port - listener == api_port - free > 0
    assert port_is_free("127.0.0.1", port) and port_is_free("127.0.0.1", api_port)


def test_equal_or_out_of_range_ports_are_refused():
    with pytest.raises(PortCheckError, match="must differ"):
        check_ports_free({"--port": ("127.0.0.1", 8123), "--api-port": ("127.0.0.1", 8123)})
    with pytest.raises(PortCheckError, match="outside 1-65535"):
        check_ports_free({"--port": ("127.0.0.1", 70000)})


@pytest.mark.parametrize("busy", ["--port", "--api-port"])
def test_second_console_exits_at_once_with_one_line_and_no_recording(busy, listener, tmp_path, capsys):
    ports = {"--port": str(_free_port()), "--api-port": str(_free_port())}
    ports[busy] = str(listener)
    argv = ["console", "--no-open", "--sessions-dir", str(tmp_path / "sessions"), "--params-dir", str(tmp_path / "params"),
            "--port", ports["--port"], "--api-port", ports["--api-port"]]
    result = {}
    # In a thread: today's console does not fail on a busy viewer port, it moves and runs on.
    worker = threading.Thread(target=lambda: result.setdefault("rc", main(argv)), daemon=True)
    worker.start()
    worker.join(30.0)
    assert not worker.is_alive(), "the console started instead of refusing the busy port"
    assert result["rc"] == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and f"{busy} " in err and str(listener) in err
    assert not (tmp_path / "sessions").exists()  # nothing was started, nothing recorded

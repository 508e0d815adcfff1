"""``supervisor router``: clients on either side of a router reach each other, and again after a restart."""
import json
import subprocess
import sys
import time

import pytest

from fieldbus.zenoh_session import ZenohLinkError, client_config, open_config, router_config
from supervisor.cli import main
from zenoh_helpers import free_port


def start_router(port):
    proc = subprocess.Popen([sys.executable, "-m", "supervisor", "router", "--listen", f"tcp/127.0.0.1:{port}"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    line = proc.stdout.readline()
    assert line.startswith("router: listening on tcp/127.0.0.1:"), (line, proc.stderr.read() if proc.poll() else "")
    return proc


def until(cond, timeout_s=10.0):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if cond():
            return True
        time.sleep(0.05)
    return False


def alive(session):
    return [str(r.ok.key_expr) for r in session.liveliness().get("test/alive/**", timeout=1.0) if r.ok]


def test_clients_meet_through_the_router_and_again_after_it_restarts():
    port = free_port()
    router = start_router(port)
    try:
        conf = client_config([f"tcp/127.0.0.1:{port}"])
        with open_config(conf) as unit, open_config(conf) as sup:
            got = []
            sub = unit.declare_subscriber("test/push", lambda s: got.append(bytes(s.payload.to_bytes())))
            token = unit.liveliness().declare_token("test/alive/1")   # both undeclared when dropped
            assert until(lambda: alive(sup) == ["test/alive/1"])
            sup.put("test/push", b"one")
            assert until(lambda: got == [b"one"])
            router.kill()
            router.wait()
            router = start_router(port)
            assert until(lambda: alive(sup) == ["test/alive/1"], timeout_s=20.0)
            assert until(lambda: (sup.put("test/push", b"two"), b"two" in got)[1], timeout_s=10.0)
            token.undeclare()
            sub.undeclare()
    finally:
        router.kill()
        router.wait()


def test_print_client_config_is_a_client_of_the_listen_endpoints(capsys):
    assert main(["router", "--listen", "tcp/127.0.0.1:7999", "--print-client-config"]) == 0
    conf = json.loads(capsys.readouterr().out)
    assert conf["mode"] == "client" and conf["connect"]["endpoints"] == ["tcp/127.0.0.1:7999"]
    assert conf["scouting"]["multicast"]["enabled"] is False


@pytest.mark.parametrize("endpoint", ["udp/127.0.0.1:7447", "127.0.0.1:7447", "tcp/127.0.0.1"])
def test_router_refuses_an_endpoint_that_is_not_tcp_host_port(endpoint, capsys):
    assert main(["router", "--listen", endpoint]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: zenoh endpoint: expected tcp/HOST:PORT, found") and err.count("\n") == 1


def test_router_config_keeps_multicast_off_and_needs_an_endpoint():
    assert router_config(["tcp/127.0.0.1:1"])["scouting"]["multicast"]["enabled"] is False
    with pytest.raises(ZenohLinkError, match="expected at least one listen endpoint"):
        router_config([])

"""The transport examples of docs/security.md on loopback: who gets a Zenoh session with a unit, who may write.

``examples/zenoh-acl*.json5`` (user/password + ACL) and ``examples/zenoh-tls*.json5`` (mutual TLS +
ACL on certificate names, certificates from ``examples/make-tls-certs.sh``). Each config is the
example file itself, with only its port and file paths replaced for the test.
"""
import io
import json
import pathlib
import shutil
import subprocess
import time

import pytest
import zenoh

from local_unit.unit import Unit
from local_unit.zenoh_link import ZenohLink
from supervisor import link as sl
from zenoh_helpers import Driver, free_port, make_doc, make_gs, wait_until

EX = pathlib.Path(__file__).resolve().parent.parent / "examples"
KEY = bytes(range(32))
SETTLE_S = 1.5          # long enough for a handshake on loopback: a peer not connected by then never will


def _no_session_with(unit_session, client_conf) -> bool:
    """Open ``client_conf`` next to the unit and tell whether the unit still has no peer after SETTLE_S."""
    with zenoh.open(client_conf):
        time.sleep(SETTLE_S)
        return unit_session.info.peers_zid() == []


# -- user/password (examples/zenoh-acl.json5) ----------------------------------------------------------------

def _usrpwd_unit(port):
    conf = zenoh.Config.from_file(str(EX / "zenoh-acl.json5"))
    conf.insert_json5("listen/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
    conf.insert_json5("transport/auth/usrpwd/dictionary_file", json.dumps(str(EX / "zenoh-credentials.txt")))
    return conf


def _usrpwd_client(port, user, password):
    conf = zenoh.Config.from_file(str(EX / "zenoh-acl-supervisor.json5"))
    conf.insert_json5("connect/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
    conf.insert_json5("transport/auth/usrpwd", json.dumps({"user": user, "password": password}))
    return conf


@pytest.mark.parametrize("user, password", [("supervisor", "wrong-password"), ("intruder", "intruder-password")])
def test_a_peer_with_a_wrong_password_never_gets_a_session_with_the_unit(user, password):
    port = free_port()
    with zenoh.open(_usrpwd_unit(port)) as us:
        assert _no_session_with(us, _usrpwd_client(port, user, password))
        with zenoh.open(_usrpwd_client(port, "supervisor", "supervisor-example-password")):    # the control case
            wait_until(lambda: len(us.info.peers_zid()) == 1, 5, "the right password to connect")


# -- mutual TLS (examples/zenoh-tls.json5) -------------------------------------------------------------------

@pytest.fixture(scope="module")
def certs(tmp_path_factory):
    if shutil.which("openssl") is None:
        pytest.skip("needs openssl to make the example certificates")
    site, other = tmp_path_factory.mktemp("site"), tmp_path_factory.mktemp("other")
    for d in (site, other):
        subprocess.run(["bash", str(EX / "make-tls-certs.sh"), str(d)], check=True, capture_output=True, timeout=120)
    return site, other


def _tls_unit(port, site):
    conf = zenoh.Config.from_file(str(EX / "zenoh-tls.json5"))
    conf.insert_json5("listen/endpoints", json.dumps([f"tls/127.0.0.1:{port}"]))
    for field, name in (("root_ca_certificate", "ca.pem"), ("listen_private_key", "unit.key"),
                        ("listen_certificate", "unit.pem")):
        conf.insert_json5(f"transport/link/tls/{field}", json.dumps(str(site / name)))
    return conf


def _tls_client(port, ca_dir, cert_dir=None, who="supervisor", scheme="tls"):
    """The supervisor example dialling ``port``: trusting ``ca_dir``'s CA, with ``cert_dir``'s ``who`` cert."""
    conf = zenoh.Config.from_file(str(EX / "zenoh-tls-supervisor.json5"))
    host = "localhost" if scheme == "tls" else "127.0.0.1"
    conf.insert_json5("connect/endpoints", json.dumps([f"{scheme}/{host}:{port}"]))
    tls = {"root_ca_certificate": str(ca_dir / "ca.pem"), "enable_mtls": True}
    if cert_dir is not None:
        tls.update(connect_private_key=str(cert_dir / f"{who}.key"), connect_certificate=str(cert_dir / f"{who}.pem"))
    conf.insert_json5("transport/link/tls", json.dumps(tls))
    return conf


def test_over_mutual_tls_only_the_supervisor_certificate_may_write_gain_sets(certs):
    site, _ = certs
    port = free_port()
    unit = Unit(make_gs(1, key=KEY), setpoint=1.0)
    with zenoh.open(_tls_unit(port, site)) as us, ZenohLink(unit, us, key=KEY, log=io.StringIO()), \
            zenoh.open(_tls_client(port, site, site, "observer")) as obs, \
            zenoh.open(_tls_client(port, site, site, "supervisor")) as sup, Driver(unit, 0.005):
        wait_until(lambda: len(us.info.peers_zid()) == 2, 10, "both certificates to connect")
        with sl.send_gainset(obs, 1, make_doc(2, key=KEY)) as pend:      # signed, but the ACL drops its put
            assert pend.wait(SETTLE_S) is None
        assert unit.gs.version == 1
        ack = sl.push(sup, 1, make_doc(3, key=KEY), timeout_s=10)
        assert ack["ok"] and unit.gs.version == 3
        assert sl.query_state(obs, 1)[1]["version"] == 3                 # reading is allowed to everyone


@pytest.mark.parametrize("case", ["no certificate", "another CA's certificate", "plain tcp"])
def test_over_mutual_tls_a_peer_without_the_sites_certificate_never_gets_a_session(certs, case):
    site, other = certs
    port = free_port()
    client = {"no certificate": lambda: _tls_client(port, site),
              "another CA's certificate": lambda: _tls_client(port, site, other),
              "plain tcp": lambda: _tls_client(port, site, site, scheme="tcp")}[case]()
    with zenoh.open(_tls_unit(port, site)) as us:
        assert _no_session_with(us, client)
        with zenoh.open(_tls_client(port, site, site)):                   # the control case
            wait_until(lambda: len(us.info.peers_zid()) == 1, 10, "the site's certificate to connect")

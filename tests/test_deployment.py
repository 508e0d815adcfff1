"""docs/deployment.md: its Zenoh router and client examples are configurations Zenoh accepts."""
import pathlib
import re

import pytest

DOC = (pathlib.Path(__file__).resolve().parents[1] / "docs" / "deployment.md").read_text()
BLOCKS = re.findall(r"```json5\n(.*?)\n```", DOC, re.S)


def test_the_page_has_a_router_and_a_client_example_with_tls_and_usrpwd():
    assert len(BLOCKS) == 2
    router, client = BLOCKS
    assert 'mode: "router"' in router and 'mode: "client"' in client
    for block in BLOCKS:
        assert "tls:" in block and "usrpwd:" in block and "multicast: { enabled: false }" in block


@pytest.mark.parametrize("block", BLOCKS, ids=["router", "client"])
def test_zenoh_parses_every_example(block):
    import zenoh
    conf = zenoh.Config.from_json5(block)          # zenoh refuses a key it does not know
    assert conf.get_json("transport/link/tls/root_ca_certificate") == '"/etc/modal-pid/ca.pem"'

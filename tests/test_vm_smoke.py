"""Smoke test: a frame sent on SocketCAN vcan0 arrives on a second bus.

Deselected by default (pyproject addopts: -m 'not vcan'); run it in the VM:
    scripts/vcan-vm.sh -- python -m pytest -m vcan -p no:cacheprovider tests/test_vm_smoke.py
"""
import pytest

can = pytest.importorskip("can")


@pytest.mark.vcan
def test_vcan0_roundtrip():
    with can.Bus(interface="socketcan", channel="vcan0") as tx, \
            can.Bus(interface="socketcan", channel="vcan0") as rx:
        sent = can.Message(arbitration_id=0x123, data=b"\xde\xad\xbe\xef",
                           is_extended_id=False)
        tx.send(sent)
        got = rx.recv(timeout=5.0)
        assert got is not None, "no frame received on vcan0 within 5 s"
        assert got.arbitration_id == 0x123
        assert not got.is_extended_id
        assert bytes(got.data) == b"\xde\xad\xbe\xef"
        assert got.channel == "vcan0"
        # tx does not see its own frame (receive_own_messages defaults to False)
        assert tx.recv(timeout=0.2) is None

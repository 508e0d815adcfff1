"""The link's Zenoh sessions and key file (fieldbus.zenoh_session, fieldbus.keyfile): loopback only, one-line errors."""

import pytest

from fieldbus.keyfile import KeyFileError, read_key_file
from fieldbus.zenoh_session import ZenohLinkError, default_config, open_session
from linkhelpers import KEY
from zenoh_helpers import free_port


def test_default_config_is_peer_loopback_only_with_multicast_off():
    conf = default_config(7447)
    eps = conf["listen"]["endpoints"] + conf["connect"]["endpoints"]
    assert conf["mode"] == "peer" and conf["scouting"]["multicast"]["enabled"] is False
    assert all(e.startswith("tcp/127.0.0.1:") for e in eps)
    assert "tcp/127.0.0.1:7447#exit_on_failure=false" in conf["listen"]["endpoints"]
    assert "tcp/127.0.0.1:0" in conf["listen"]["endpoints"]
    assert default_config(7447, listen=False)["listen"]["endpoints"] == ["tcp/127.0.0.1:0"]


def test_a_user_config_that_leaves_multicast_on_is_warned_about(tmp_path, capsys):
    path = tmp_path / "z.json5"
    path.write_text('{mode: "peer", listen: {endpoints: ["tcp/127.0.0.1:%d"]}}' % free_port())
    with open_session(str(path)):
        pass
    assert "multicast" in capsys.readouterr().err


def test_a_port_held_by_a_program_that_is_not_zenoh_gives_a_one_line_error():
    import socket
    with socket.socket() as srv:
        srv.bind(("127.0.0.1", 0))
        srv.listen()
        with pytest.raises(ZenohLinkError, match=r"does not answer Zenoh.*--zenoh-port") as exc:
            open_session(port=srv.getsockname()[1], strict=True)
    assert "\n" not in str(exc.value)


def test_unreadable_zenoh_config_and_bad_port_are_one_line_errors(tmp_path):
    with pytest.raises(ZenohLinkError, match="expected a JSON5 file, found none"):
        open_session(str(tmp_path / "missing.json5"))
    bad = tmp_path / "bad.json5"
    bad.write_text("{mode: 'peer', listen: {")
    with pytest.raises(ZenohLinkError, match="bad.json5"):
        open_session(str(bad))
    with pytest.raises(ZenohLinkError, match="expected an integer 1..65535, found 70000"):
        open_session(port=70000)


def test_key_file_is_hex_or_raw_bytes_and_at_least_16_bytes(tmp_path):
    hexfile, raw, short = tmp_path / "k.hex", tmp_path / "k.bin", tmp_path / "k.short"
    hexfile.write_text(KEY.hex() + "\n")
    raw.write_bytes(b"\xff" * 20)
    short.write_text("abcd")
    for p in (hexfile, raw, short):
        p.chmod(0o600)
    assert read_key_file(hexfile) == KEY and read_key_file(raw) == b"\xff" * 20
    with pytest.raises(KeyFileError, match="at least 16 bytes, found 2"):
        read_key_file(short)

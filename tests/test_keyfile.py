"""fieldbus.keyfile: the default key path, a new key (0600, never over an old one), reading keys safely."""
import os
import stat
import threading

import pytest

from fieldbus import keyfile
from fieldbus.keyfile import KeyExistsError, KeyFileError


def _mode(path) -> int:
    return stat.S_IMODE(os.stat(path).st_mode)


def test_the_env_var_names_the_default_key_file(monkeypatch, tmp_path):
    monkeypatch.setenv(keyfile.KEY_ENV, str(tmp_path / "k"))
    monkeypatch.setenv("XDG_CONFIG_HOME", str(tmp_path / "xdg"))
    assert keyfile.default_path() == tmp_path / "k"


def test_without_the_env_var_the_default_follows_xdg_then_home(monkeypatch, tmp_path):
    monkeypatch.delenv(keyfile.KEY_ENV)
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    monkeypatch.setenv("XDG_CONFIG_HOME", str(tmp_path / "xdg"))
    assert keyfile.default_path() == tmp_path / "xdg" / "modal-pid" / "key"
    monkeypatch.setenv("XDG_CONFIG_HOME", "relative/dir")         # the XDG spec: relative paths are ignored
    assert keyfile.default_path() == tmp_path / "home" / ".config" / "modal-pid" / "key"
    monkeypatch.delenv("XDG_CONFIG_HOME")
    assert keyfile.default_path() == tmp_path / "home" / ".config" / "modal-pid" / "key"


def test_the_suite_never_points_at_the_real_home():
    assert os.environ[keyfile.KEY_ENV] == str(keyfile.default_path())
    assert not str(keyfile.default_path()).startswith(os.path.expanduser("~/.config"))


def test_generate_makes_a_0700_directory_and_a_0600_file_of_32_random_bytes_in_hex(tmp_path):
    path = tmp_path / "new" / "dir" / "key"
    assert keyfile.generate(path) == path
    text = path.read_text()
    assert len(text) == 65 and text.endswith("\n") and bytes.fromhex(text.strip())
    assert _mode(path) == 0o600 and _mode(path.parent) == 0o700
    assert keyfile.read_key_file(path) == bytes.fromhex(text)
    other = keyfile.generate(tmp_path / "other")
    assert other.read_text() != text                               # 256 random bits: never the same twice
    assert sorted(os.listdir(path.parent)) == ["key"]             # no temporary file left beside it


def test_generate_refuses_to_overwrite_a_key_unless_forced(tmp_path):
    path = keyfile.generate(tmp_path / "key")
    old = path.read_text()
    with pytest.raises(KeyExistsError, match=r"key: expected no file there, found one \(--force replaces it\)"):
        keyfile.generate(path)
    assert path.read_text() == old
    keyfile.generate(path, force=True)
    assert path.read_text() != old and _mode(path) == 0o600
    assert sorted(os.listdir(tmp_path)) == ["key"]


def test_generate_refuses_a_directory_and_a_parent_that_is_a_file(tmp_path):
    with pytest.raises(KeyFileError, match="expected a file path, found a directory"):
        keyfile.generate(tmp_path)
    (tmp_path / "file").write_text("x")
    with pytest.raises(KeyFileError, match="cannot make its directory"):
        keyfile.generate(tmp_path / "file" / "key")


def test_reading_a_fifo_is_refused_at_once_instead_of_waiting_for_a_writer(tmp_path):
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    got = {}

    def read():
        try:
            keyfile.read_key_file(fifo)
        except KeyFileError as exc:
            got["error"] = str(exc)
    t = threading.Thread(target=read, daemon=True)
    t.start()
    t.join(10)
    assert not t.is_alive(), "read_key_file blocked on a FIFO"
    assert got["error"].endswith("fifo: expected a regular file, found a FIFO")


@pytest.mark.parametrize("content, text", [(b"a" * 4097, "at most 4096 bytes"),
                                           (b"00" * 15, "at least 16 bytes, found 15")])
def test_a_key_file_of_the_wrong_size_is_refused(tmp_path, content, text):
    path = tmp_path / "key"
    path.write_bytes(content)
    with pytest.raises(KeyFileError, match=text):
        keyfile.read_key_file(path)


def test_a_directory_is_not_a_key_file(tmp_path):
    with pytest.raises(KeyFileError, match=r"cannot be read \(Is a directory\)"):
        keyfile.read_key_file(tmp_path)


def test_load_default_is_none_without_a_file_and_the_key_with_one(_key_file_off_the_real_home):
    assert keyfile.load_default() is None
    path = keyfile.generate()
    assert path == _key_file_off_the_real_home
    assert keyfile.load_default() == bytes.fromhex(path.read_text())


def test_a_broken_default_key_is_an_error_not_a_silent_no_key(_key_file_off_the_real_home):
    path = _key_file_off_the_real_home
    path.parent.mkdir(parents=True)
    path.write_text("short")
    with pytest.raises(KeyFileError, match="at least 16 bytes"):
        keyfile.load_default()


def test_an_explicit_key_file_wins_over_the_default(tmp_path):
    keyfile.generate()
    mine = tmp_path / "mine"
    mine.write_bytes(b"\x01" * 20)
    assert keyfile.load_key(str(mine)) == b"\x01" * 20
    assert keyfile.load_key(None) == keyfile.load_default() != b"\x01" * 20


def test_ensure_default_key_makes_one_key_once_and_says_so(capsys):
    path = keyfile.ensure_default_key()
    first = path.read_text()
    assert f"made a new HMAC key at {path}" in capsys.readouterr().err
    assert keyfile.ensure_default_key() == path and path.read_text() == first
    assert capsys.readouterr().err == ""


def test_ensure_default_key_takes_the_key_another_process_just_made(monkeypatch, capsys):
    real = keyfile.generate

    def racing(path=None, **kw):           # another process wins between the check and the write
        real(path)
        raise KeyExistsError("found one")
    monkeypatch.setattr(keyfile, "generate", racing)
    path = keyfile.ensure_default_key()
    assert keyfile.read_key_file(path) and "made a new" not in capsys.readouterr().err

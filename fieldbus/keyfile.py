"""The HMAC key every process reads: an explicit ``--key-file``, else the default key file.

The default key file is ``$MODAL_PID_KEY_FILE`` when that is set, else
``$XDG_CONFIG_HOME/modal-pid/key``, else ``~/.config/modal-pid/key`` (:func:`default_path`).
``supervisor keygen`` writes it (:func:`generate`: 32 random bytes as hex, the directory
0700, the file 0600, never over an existing key unless asked); the supervisor signs with
it and a unit checks with it whenever it is there (:func:`load_key`). ``supervisor bench``
and ``demo`` make it when there is none (:func:`ensure_default_key`), so a push from
another shell on the same host signs with the key of their units. Keys are never taken
from a command line. The threat model: ``docs/security.md``.
"""
from __future__ import annotations

import contextlib
import os
import re
import secrets
import stat
import sys
from pathlib import Path

from .cliinput import file_kind

KEY_ENV = "MODAL_PID_KEY_FILE"     # overrides the default path (the test suite points it into a temp dir)
KEY_MIN_BYTES = 16
KEY_MAX_BYTES = 4096               # a key file larger than this is not a key
NEW_KEY_BYTES = 32


class KeyFileError(OSError):
    """A key file that cannot be read, written or used (one-line message)."""


class KeyExistsError(KeyFileError, FileExistsError):
    """:func:`generate` found a key where it was to write one (and was not asked to replace it)."""


def default_path() -> Path:
    """Where the default key lives: ``$MODAL_PID_KEY_FILE``, else the XDG config directory's ``modal-pid/key``."""
    env = os.environ.get(KEY_ENV)
    if env:
        return Path(env).expanduser()
    xdg = os.environ.get("XDG_CONFIG_HOME")
    base = Path(xdg) if xdg and os.path.isabs(xdg) else Path.home() / ".config"
    return base / "modal-pid" / "key"


def read_key_file(path) -> bytes:
    """The HMAC key in ``path``: hex digits (whitespace ignored, e.g. ``openssl rand -hex 32``) are
    decoded, any other content is the key's raw bytes. Keys are never taken from a command line.

    Raises
    ------
    KeyFileError
        Not a regular file (a FIFO is refused, never waited on), unreadable, larger than 4096
        bytes, or a key shorter than 16 bytes.
    """
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK)
        with os.fdopen(fd, "rb") as fh:
            mode = os.fstat(fh.fileno()).st_mode
            if not stat.S_ISREG(mode):
                raise KeyFileError(f"key file {path}: expected a regular file, found {file_kind(mode)}")
            raw = fh.read(KEY_MAX_BYTES + 1)
    except KeyFileError:
        raise
    except OSError as exc:
        raise KeyFileError(f"key file {path}: cannot be read ({exc.strerror})") from None
    if len(raw) > KEY_MAX_BYTES:
        raise KeyFileError(f"key file {path}: expected a key of at most {KEY_MAX_BYTES} bytes, found a larger file")
    text = b"".join(raw.split())
    key = raw
    if text and len(text) % 2 == 0 and re.fullmatch(rb"[0-9a-fA-F]+", text):
        key = bytes.fromhex(text.decode("ascii"))
    if len(key) < KEY_MIN_BYTES:
        raise KeyFileError(f"key file {path}: expected a key of at least {KEY_MIN_BYTES} bytes, found {len(key)}")
    if mode & 0o077:
        print(f"warning: key file {path} is readable by others (chmod 600 it)", file=sys.stderr)
    return key


def load_default() -> bytes | None:
    """The key in :func:`default_path`, or None when there is no file there.

    Raises
    ------
    KeyFileError
        A file is there but cannot be used (see :func:`read_key_file`).
    """
    path = default_path()
    return read_key_file(path) if os.path.lexists(path) else None


def load_key(key_file=None) -> bytes | None:
    """The key a process uses: ``key_file`` when given (it wins), else :func:`load_default`."""
    return read_key_file(key_file) if key_file else load_default()


def generate(path=None, *, force: bool = False) -> Path:
    """Write a new key (32 random bytes as hex) to ``path`` (default :func:`default_path`); returns the path.

    The directory is made 0700 if it is missing. The key is written to a file beside it,
    created 0600 with ``O_EXCL``, then hard-linked to ``path`` (which fails if a key is there,
    so a reader never sees a half-written key) or, with ``force``, renamed over the old key.

    Raises
    ------
    KeyFileError
        The file cannot be written; :class:`KeyExistsError` when a key is already there (and not ``force``).
    """
    path = Path(path) if path is not None else default_path()
    if path.is_dir():
        raise KeyFileError(f"key file {path}: expected a file path, found a directory")
    if os.path.lexists(path) and not force:
        raise KeyExistsError(f"key file {path}: expected no file there, found one (--force replaces it)")
    try:
        os.makedirs(path.parent, mode=0o700, exist_ok=True)
    except OSError as exc:
        raise KeyFileError(f"key file {path}: cannot make its directory {path.parent} ({exc.strerror})") from None
    tmp = path.with_name(f".{path.name}.{secrets.token_hex(4)}.tmp")
    try:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
        with os.fdopen(fd, "w") as fh:
            fh.write(secrets.token_hex(NEW_KEY_BYTES) + "\n")
            fh.flush()
            os.fsync(fh.fileno())
        (os.replace if force else os.link)(tmp, path)    # link: atomic, and never over an existing key
    except FileExistsError:
        raise KeyExistsError(f"key file {path}: expected no file there, found one (--force replaces it)") from None
    except OSError as exc:
        raise KeyFileError(f"key file {path}: cannot be written ({exc.strerror})") from None
    finally:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
    return path


def ensure_default_key(log=None) -> Path:
    """The default key file, written first if there is none (``supervisor bench`` and ``demo``).

    A note goes to ``log`` (default stderr) when a key is made. Two processes starting at
    once make one key: the second finds the first one's file.

    Raises
    ------
    KeyFileError
        A file is there but cannot be used, or none can be written.
    """
    path = default_path()
    if not os.path.lexists(path):
        try:
            generate(path)
            print(f"note: made a new HMAC key at {path} (0600): units check and supervisor commands sign "
                  "with it (supervisor keygen, docs/security.md)", file=log or sys.stderr)
        except KeyExistsError:
            pass                               # another process made it first: use theirs
    read_key_file(path)
    return path

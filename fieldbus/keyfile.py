"""The HMAC key file every process reads (never a key on a command line)."""
from __future__ import annotations

import os
import re
import sys

KEY_MIN_BYTES = 16


class KeyFileError(OSError):
    """A key file that cannot be read or holds too short a key (one-line message)."""


def read_key_file(path) -> bytes:
    """The HMAC key in ``path``: hex digits (whitespace ignored, e.g. ``openssl rand -hex 32``) are
    decoded, any other content is the key's raw bytes. Keys are never taken from a command line.

    Raises
    ------
    KeyFileError
        Unreadable file, or a key shorter than 16 bytes.
    """
    try:
        with open(path, "rb") as fh:
            raw = fh.read()
        mode = os.stat(path).st_mode
    except OSError as exc:
        raise KeyFileError(f"key file {path}: cannot be read ({exc.strerror})") from None
    text = b"".join(raw.split())
    key = raw
    if text and len(text) % 2 == 0 and re.fullmatch(rb"[0-9a-fA-F]+", text):
        key = bytes.fromhex(text.decode("ascii"))
    if len(key) < KEY_MIN_BYTES:
        raise KeyFileError(f"key file {path}: expected a key of at least {KEY_MIN_BYTES} bytes, found {len(key)}")
    if mode & 0o077:
        print(f"warning: key file {path} is readable by others (chmod 600 it)", file=sys.stderr)
    return key

"""The local unit's persistent copy of the last accepted gain set (restart from it).

The link thread writes it after the loop has applied a pushed set (never the loop
thread): write a temp file in the same directory, flush + fsync, ``os.replace`` over
the store, fsync the directory. A power cut leaves either the old or the new file.

At start the unit runs the newer (higher version) of its configured gain file and
the stored set, so a restart never rolls a pushed set back to an older file, and a
newer file deployed by hand still wins. A stored file that does not pass the
gain-set checks (checksum, node, signature when a key is set) is reported in one
line on stderr and ignored: the unit then starts from its configured file.
"""
from __future__ import annotations

import os
import sys
import tempfile

from contract import gainset
from contract.errors import GainSetError
from contract.reasons import Reason


def write_atomic(path, data: bytes) -> None:
    """Replace ``path`` by ``data`` atomically and durably (temp file, fsync, rename, fsync dir)."""
    path = os.fspath(path)
    folder = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(prefix="." + os.path.basename(path) + ".", suffix=".tmp", dir=folder)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
    dfd = os.open(folder, os.O_RDONLY)
    try:
        os.fsync(dfd)
    finally:
        os.close(dfd)


class Store:
    """The stored gain set at ``path`` (a sealed gain-set JSON file, like any gain file).

    Parameters
    ----------
    path : str or os.PathLike
        The file; its directory must exist and be writable.
    """

    def __init__(self, path):
        self.path = os.fspath(path)

    def save(self, doc: dict) -> None:
        """Persist a (sealed) gain-set document atomically."""
        write_atomic(self.path, gainset.dumps(doc).encode("utf-8"))

    def load(self, node: int | None = None, key: bytes | None = None):
        """The stored :class:`~contract.gainset.GainSet`, or None when there is no file.

        Raises
        ------
        GainSetError
            The file exists but is corrupt, for another node, or not signed with ``key``.
        """
        if not os.path.exists(self.path):
            return None
        return gainset.load(self.path, node=node, key=key)

    def __repr__(self):
        return f"Store({self.path!r})"


def startup_gainset(configured=None, store=None, node: int | None = None, key: bytes | None = None,
                    log=None):
    """The gain set to start from: the newer of the configured file and the stored set.

    Parameters
    ----------
    configured : str or None
        The configured gain file (``--gainset``).
    store : Store, str or None
        The store (``--store``).
    node, key
        Checks applied to the stored set (node id; HMAC key when one is configured).
    log : file or None
        Where the one-line reports go (default stderr).

    Raises
    ------
    GainSetError
        Neither a usable configured file nor a usable stored set.
    """
    log = log or sys.stderr
    if store is not None and not isinstance(store, Store):
        store = Store(store)
    stored = None
    if store is not None:
        try:
            stored = store.load(node=node, key=key)
        except GainSetError as exc:
            print(f"local-unit: stored gain set ignored ({exc}); starting from the configured file", file=log)
    if configured is None:
        if stored is None:
            raise GainSetError("local-unit: expected --gainset FILE (or a valid --store), found none",
                               reason=Reason.MISSING)
        return stored
    try:
        conf = gainset.load(configured, node=node)
    except GainSetError as exc:
        if stored is None:
            raise
        print(f"local-unit: configured gain file ignored ({exc}); starting from the stored set "
              f"version {stored.version}", file=log)
        return stored
    if stored is not None and stored.version >= conf.version:
        return stored
    return conf

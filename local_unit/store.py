"""The local unit's persistent copy of the last accepted gain set (restart from it), and its replay floor.

The link thread writes it after the loop has applied a pushed set (never the loop
thread). Each file is written the same way (:func:`write_atomic`): its one fixed temp
file ``.NAME.tmp`` in the same directory, flush + fsync, ``os.replace`` over the file,
fsync the directory. A power cut or kill -9 leaves either the old or the new file, and at
most one stale temp file per file, which the next start removes (:meth:`Store.clean`).

Two files: ``STORE`` is the sealed gain set (a gain-set JSON file like any other) and
``STORE.floor`` the *replay floor*, the highest version this store ever held, as
``{"schema": "modal-pid/floor/1", "replay_floor": V, "checksum": "sha256:..."}``. A save
writes the floor first, then the set, so the floor is durable before the set that raises
it. The unit's link refuses any push whose version is not above the floor
(:meth:`Store.floor`: the larger of the floor file and the stored set's version), so a
damaged store file does not reopen older versions to replay.

At start the unit runs the newer (higher version) of its configured gain file and the
stored set, so a restart never rolls a pushed set back to an older file, and a newer file
deployed by hand still wins. A stored file that does not pass the gain-set checks
(bounds, checksum, node, signature when a key is set) is reported in one line on stderr,
with the floor that stays, and ignored: the unit then starts from its configured file.

The operator's escape hatch, on the unit's host with the unit stopped:
``local-unit --reset-replay-floor STORE`` moves the stored set aside
(``STORE.reset``) and removes the floor, so the unit starts from ``--gainset`` again and
its floor is that file's version (:func:`reset_replay_floor`).
"""
from __future__ import annotations

import hashlib
import json
import os
import re
import sys
import time

from contract import gainset
from contract.errors import GainSetError
from contract.reasons import Reason

FLOOR_SCHEMA = "modal-pid/floor/1"
FLOOR_SUFFIX = ".floor"          # STORE.floor: the replay floor
RESET_SUFFIX = ".reset"          # STORE.reset: where --reset-replay-floor moves the stored set


def temp_path(path) -> str:
    """The one temp file of ``path``: ``.NAME.tmp`` in the same directory."""
    folder, name = os.path.split(os.path.abspath(os.fspath(path)))
    return os.path.join(folder, f".{name}.tmp")


def write_atomic(path, data: bytes) -> None:
    """Replace ``path`` by ``data`` atomically and durably (its fixed temp file, fsync, rename, fsync dir)."""
    path = os.fspath(path)
    folder, tmp = os.path.dirname(os.path.abspath(path)), temp_path(path)
    try:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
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


def _floor_checksum(version: int) -> str:
    body = {"schema": FLOOR_SCHEMA, "replay_floor": version}
    return "sha256:" + hashlib.sha256(gainset.canonical(body)).hexdigest()


class Store:
    """The stored gain set at ``path`` (a sealed gain-set JSON file) and its replay floor ``path.floor``.

    Parameters
    ----------
    path : str or os.PathLike
        The file; its directory must exist and be writable.
    """

    def __init__(self, path):
        self.path = os.fspath(path)
        self.floor_path = self.path + FLOOR_SUFFIX

    def save(self, doc: dict) -> None:
        """Persist a (sealed) gain-set document atomically, its version in the floor file first."""
        version = doc["version"]
        try:
            higher = version > self.read_floor()
        except ValueError:              # a damaged floor file is replaced by this version
            higher = True
        if higher:
            write_atomic(self.floor_path, self._floor_bytes(version))
        write_atomic(self.path, gainset.dumps(doc).encode("utf-8"))

    @staticmethod
    def _floor_bytes(version: int) -> bytes:
        doc = {"schema": FLOOR_SCHEMA, "replay_floor": version, "checksum": _floor_checksum(version)}
        return (json.dumps(doc) + "\n").encode("ascii")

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

    def read_floor(self) -> int:
        """The floor file's version (0 when there is none).

        Raises
        ------
        ValueError
            The floor file exists but is damaged (one line naming it).
        """
        if not os.path.exists(self.floor_path):
            return 0
        try:
            doc = gainset.loads(gainset.read_file(self.floor_path))
        except GainSetError as exc:
            raise ValueError(f"replay floor file {self.floor_path}: {str(exc).removeprefix('gain set: ')}") from None
        v = doc.get("replay_floor") if isinstance(doc, dict) else None
        if isinstance(v, bool) or not isinstance(v, int) or doc.get("checksum") != _floor_checksum(v):
            raise ValueError(f"replay floor file {self.floor_path}: expected a version with its checksum, "
                             f"found {str(doc)[:60]}")
        return v

    def floor(self, log=None) -> int:
        """The replay floor: the larger of the floor file and the stored set's version (0: neither).

        A damaged floor file or stored set counts as absent; with ``log`` that is said in one line.
        """
        try:
            floor = self.read_floor()
        except ValueError as exc:
            floor = 0
            if log is not None:
                print(f"local-unit: {exc}; the floor is the stored set's version", file=log)
        try:
            stored = self.load()
        except GainSetError:
            stored = None
        return max(floor, stored.version if stored is not None else 0)

    def clean(self) -> list:
        """Remove the stale temp files of killed writes (this store's and its floor's); their names."""
        folder, name = os.path.split(os.path.abspath(self.path))
        stale = re.compile(rf"^\.{re.escape(name)}(?:{re.escape(FLOOR_SUFFIX)}|\.[a-z0-9_]{{8}})?\.tmp$")
        removed = []
        for entry in sorted(os.listdir(folder)):
            if stale.match(entry):
                try:
                    os.unlink(os.path.join(folder, entry))
                    removed.append(entry)
                except OSError:
                    pass
        return removed

    def __repr__(self):
        return f"Store({self.path!r})"


def _ignored_store_line(exc, store: Store, floor: int) -> str:
    kept = (f"the replay floor stays at version {floor}" if floor else
            f"no replay floor survives ({store.floor_path} missing): only the configured version guards replays")
    return f"local-unit: stored gain set ignored ({exc}); starting from the configured file; {kept}"


def startup_gainset(configured=None, store=None, node: int | None = None, key: bytes | None = None,
                    log=None, now_s=time.time):
    """The gain set to start from: the newer of the configured file and the stored set.

    Stale temp files of the store are removed first (one line says so).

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
    now_s : callable
        The host's UTC clock, s (a floor beyond it by :data:`contract.gainset.VERSION_AHEAD_MS` is reported).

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
        removed = store.clean()
        if removed:
            print(f"local-unit: removed {len(removed)} stale temp file(s) of an interrupted write: "
                  f"{', '.join(removed)}", file=log)
        floor = store.floor(log)
        try:
            stored = store.load(node=node, key=key)
        except GainSetError as exc:
            print(_ignored_store_line(exc, store, floor), file=log)
        _warn_far_floor(store, floor, now_s, log)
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


def _warn_far_floor(store: Store, floor: int, now_s, log) -> None:
    """One line when the floor is beyond what any push may carry (set before the clock bound existed)."""
    limit = int(now_s() * 1000) + gainset.VERSION_AHEAD_MS
    if floor > limit:
        print(f"local-unit: replay floor {floor} of {store.path} is beyond any version a push may carry "
              f"(at most {limit}, a day past this host's clock in ms): every push will be refused; stop the "
              f"unit and run 'local-unit --reset-replay-floor {store.path}'", file=log)


def reset_replay_floor(path, log=None) -> str:
    """The escape hatch: move the stored set to ``path.reset``, remove the floor file and stale temps.

    The unit must be stopped; it then starts from its ``--gainset`` file, whose version is the
    new floor. Returns the one line it also prints to ``log`` (default stdout).

    Raises
    ------
    OSError
        Nothing to reset (neither the store nor its floor file exists), or a file cannot be moved.
    """
    st = Store(path)
    if not os.path.exists(st.path) and not os.path.exists(st.floor_path):
        raise FileNotFoundError(2, f"no store {st.path} (nor {st.floor_path}) to reset")
    floor = st.floor()
    st.clean()
    if os.path.exists(st.path):
        os.replace(st.path, st.path + RESET_SUFFIX)
    if os.path.exists(st.floor_path):
        os.unlink(st.floor_path)
    line = (f"local-unit: replay floor of {st.path} reset from version {floor}: the stored set is in "
            f"{st.path + RESET_SUFFIX}; the unit starts from its --gainset file")
    print(line, file=log or sys.stdout)
    return line

"""The gain-set download of ``src/sdo.c`` from Python: its ctypes mirror and a driver over a host ``app_t``.

Used by ``tests/test_firmware_sdo.py`` (on this folder's ``sys.path`` beside ``fwharness``).
:func:`attach` adds the receiver's functions and its struct to a loaded :class:`fwharness.Lib`;
:class:`HostUnit` is one app and one receiver fed with ``contract.sdo`` frames, answering them.
"""
from __future__ import annotations

import ctypes as ct

from fwharness import FirmwareError

SDO_OUT_MAX = 2          # sdo.h


class Sdo(ct.Structure):
    _fields_ = [("size", ct.c_uint16), ("pos", ct.c_uint16), ("head", ct.c_uint8 * 4), ("y0_q16", ct.c_int64),
                ("crc", ct.c_uint32), ("setpoint", ct.c_uint8), ("toggle", ct.c_uint8), ("to", ct.c_void_p)]


def attach(lib):
    """``lib`` (a fwharness.Lib) with ``sdo_*`` typed and ``lib.Sdo``; its size checked against the build."""
    dll = lib.dll
    dll.sdo_sizeof.restype = ct.c_size_t
    if dll.sdo_sizeof() != ct.sizeof(Sdo):
        raise FirmwareError(f"{lib.path}: struct sdo_t: expected {dll.sdo_sizeof()} bytes as compiled, "
                            f"the ctypes mirror has {ct.sizeof(Sdo)}")
    P = ct.POINTER
    sigs = {"sdo_init": (None, [P(Sdo)]),
            "sdo_on_frame": (ct.c_int, [P(Sdo), P(lib.App), P(lib.CanFrame), P(lib.CanFrame)]),
            "sdo_poll_ack": (ct.c_int, [P(lib.App), P(lib.CanFrame)]),
            "sdo_check": (ct.c_int, [P(lib.Gainset), ct.c_uint8]),
            "sdo_crc32": (ct.c_uint32, [ct.c_uint32, ct.c_char_p, ct.c_uint32])}
    for name, (res, args) in sigs.items():
        fn = getattr(dll, name)
        fn.restype, fn.argtypes = res, args
        setattr(lib, name, fn)
    lib.Sdo = Sdo
    return lib


class HostUnit:
    """One ``app_t`` (node, no gain set: pre-operational) and its ``sdo_t``; frames in, frames out."""

    def __init__(self, lib, node: int = 1, gs=None, y0_q16: int = 0, fault_limit: int = 3):
        self.lib, self.node = lib, node
        self.app, self.rx = lib.App(), Sdo()
        self._gs = lib.gainset(gs) if gs is not None else None        # kept alive while it runs
        rc = lib.app_init(ct.byref(self.app), node, ct.byref(self._gs) if self._gs is not None else None,
                          y0_q16, fault_limit)
        if rc:
            raise FirmwareError(f"app_init: expected 0, found {rc}")
        lib.sdo_init(ct.byref(self.rx))

    def _frame(self, arbitration_id: int, data: bytes):
        f = self.lib.CanFrame()
        f.id, f.len = arbitration_id, len(data)
        for i, b in enumerate(data):
            f.data[i] = b
        return f

    @staticmethod
    def _out(frames, k: int) -> list:
        return [(frames[i].id, bytes(frames[i].data[:frames[i].len])) for i in range(k)]

    def sdo(self, arbitration_id: int, data: bytes) -> list:
        """One SDO request in; the (id, data) frames the receiver answers, then the acks (as main_unit.c)."""
        out = (self.lib.CanFrame * SDO_OUT_MAX)()
        k = self.lib.sdo_on_frame(ct.byref(self.rx), ct.byref(self.app), ct.byref(self._frame(arbitration_id, data)),
                                  out)
        return self._out(out, k) + self.acks()

    def frame(self, arbitration_id: int, data: bytes) -> list:
        """Any other frame to the app (SYNC, ADC); what it answers, then the acks (sdo_poll_ack)."""
        out = (self.lib.CanFrame * self.lib.dll.fw_option(2))()
        got = self._out(out, self.lib.app_on_frame(ct.byref(self.app), ct.byref(self._frame(arbitration_id, data)),
                                                   out))
        return got + self.acks()

    def acks(self) -> list:
        out, one = [], self.lib.CanFrame()
        while self.lib.sdo_poll_ack(ct.byref(self.app), ct.byref(one)):
            out.append((one.id, bytes(one.data[:one.len])))
        return out

    def download(self, frames) -> list:
        """Every (id, data) of ``frames`` (a whole transfer, sent without waiting); all the answers."""
        return [r for cid, data in frames for r in self.sdo(cid, data)]


def acks_applied(lib) -> bool:
    """True when the app acks a gain set it applies (the state machine; the interim app.c acked nothing)."""
    import sys
    from pathlib import Path
    root = str(Path(__file__).resolve().parents[2])
    if root not in sys.path:
        sys.path.insert(0, root)
    from contract import gainset_image as gi, sdo
    from contract.gainset import parse
    from supervisor.pipeline import build
    from supervisor.spec import DesignSpec
    unit = HostUnit(lib)
    image = gi.encode(parse(build(DesignSpec(version=1)).doc))
    answers = unit.download(sdo.encode(f) for f in [sdo.Initiate(1, len(image)), *sdo.segments(1, image)])
    return any(cid == sdo.RESPONSE_BASE + 1 and data[0] == sdo.CMD_ACK | 1 for cid, data in answers)

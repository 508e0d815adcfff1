"""The C unit (``firmware/include/app.h``) and ``local_unit.unit.Unit`` side by side, frame for frame.

:class:`Twin` gives every call to both and compares, after each one: the frames sent (id and
bytes), the fault counters, the mode, the sample numbers, the loop state and the acks. The
Python unit is given the C build's capacities (stage box, ack queue), so a full box or a
dropped ack happens on both at the same call. ``fwscenario.py`` drives a :class:`Twin` through
random closed loops with faults of every kind (``tests/test_firmware_unit.py``).
"""
from __future__ import annotations

import ctypes as ct
import struct

from contract import frames as fr
from contract.reasons import Reason
from contract.scaling import setpoint_q
from local_unit.faults import FAULT_KINDS
from local_unit.rings import StageBox
from local_unit.unit import Staged, StageKind, Unit

from fwharness import APP_FAULTS, APP_OUT_MAX

U32 = 0xFFFFFFFF


class Mismatch(AssertionError):
    """The C unit and the Python unit answered one call differently."""


class Twin:
    """One gain set ``gs`` on a Python :class:`Unit` and on a C ``app_t`` of ``lib`` (a fwharness.Lib)."""

    def __init__(self, lib, gs, *, fault_limit: int = 3, setpoint: float = 0.0):
        self.lib, self.keep, self.calls = lib, [], 0
        self.unit = Unit(gs, fault_limit=fault_limit, setpoint=setpoint, acks=lib.ack_max)
        self.unit.inbox = StageBox(lib.stage_max)
        self.app = lib.App()
        self.out = (lib.CanFrame * APP_OUT_MAX)()
        rc = lib.app_init(ct.byref(self.app), gs.node, self._c(gs), setpoint_q(setpoint, gs.y_lsb), fault_limit)
        if rc != 0:
            raise Mismatch(f"app_init: expected 0, found {rc}")
        self.last_dac = None          # the newest DAC frame's count (what the I/O node would apply)
        self.seen = {}                # ("frame", kind) and ("ack", (ok, reason)): how many
        self.check("init", [], 0)

    def _c(self, gs):
        c = self.lib.gainset(gs)
        self.keep.append(c)           # the C unit points at it until it is replaced
        return ct.byref(c)

    # -- the calls, each on both sides -------------------------------------------------------
    def frame(self, arbitration_id: int, data: bytes) -> list:
        """A received frame (0..8 bytes); the frames both sent."""
        data = bytes(data)
        py = self.unit.on_frame(arbitration_id, data)
        cf = self.lib.CanFrame(arbitration_id, len(data), (ct.c_uint8 * 8)(*data))
        n = self.lib.app_on_frame(ct.byref(self.app), ct.byref(cf), self.out)
        return self.check(("frame", hex(arbitration_id), data.hex()), py, n)

    def expire(self) -> list:
        return self.check("expire", self.unit.expire(), self.lib.app_expire(ct.byref(self.app), self.out))

    def count(self, fault) -> None:
        self.unit.count(fault)
        self.lib.app_count(ct.byref(self.app), int(fault))
        self.check(("count", fault.key), [], 0)

    def stage_gainset(self, gs, apply_at=None) -> None:
        self.unit.stage(Staged(StageKind.GAINSET, gs, apply_at, token=int(StageKind.GAINSET)))
        self.lib.app_stage(ct.byref(self.app), self._c(gs), (apply_at or 0) & U32, apply_at is not None)
        self.check(("stage gain set", gs.version, apply_at), [], 0)

    def stage_setpoint(self, y0: float, apply_at=None) -> None:
        q16 = setpoint_q(y0, self.unit.gs.y_lsb)
        self.unit.stage(Staged(StageKind.SETPOINT, y0, apply_at, token=int(StageKind.SETPOINT)))
        self.lib.app_stage_setpoint(ct.byref(self.app), q16, (apply_at or 0) & U32, apply_at is not None)
        self.check(("stage set-point", q16, apply_at), [], 0)

    def take_acks(self) -> list:
        """Every ack not taken yet, from both (compared): (kind, ok, reason, value, sample) tuples."""
        py, c, ack = [], [], self.lib.Ack()
        while (rec := self.unit.acks.pop()) is not None:
            py.append((rec.token, int(rec.ok), int(rec.reason), rec.value, rec.sample & U32))
        while self.lib.app_take_ack(ct.byref(self.app), ct.byref(ack)):
            c.append((ack.kind, int(ack.reason == Reason.NONE), ack.reason, ack.value, ack.sample))   # ok: reason 0
        if py != c:
            raise Mismatch(f"call {self.calls} take acks: Python {py}, C {c}")
        for rec in py:
            key = ("ack", f"{StageKind(rec[0]).name.lower()} {Reason(rec[2]).name.lower()}")
            self.seen[key] = self.seen.get(key, 0) + 1
        return py

    # -- comparison ----------------------------------------------------------------------------
    def state(self) -> tuple:
        """What both must agree on after every call, from the Python side and from the C side."""
        u, a = self.unit, self.app
        s, S = u.s, a.loop
        n = u.gs.n
        # the C unit has no manual mode, so no lease counter: it must agree on the kinds it has, and the
        # Python unit must count none of the others in these runs
        counts = [u.faults[k] for k in FAULT_KINDS]
        py = (counts[:APP_FAULTS] + [sum(counts[APP_FAULTS:])], u.mode, u.consecutive, u.open_sample is not None,
              (u.open_sample or 0) & U32, u.last_sample >= 0, u.last_sample & U32, u.dac_counter, u.y0_q16,
              u.gs.version, len(u.inbox), u.acks.dropped, s.u_q, s.dac_prev, s.y0_q, list(s.xhat)[:n])
        c = (list(a.faults) + [0], a.mode, a.consecutive, bool(a.is_open), a.open_sample if a.is_open else 0,
             bool(a.started), a.last_sample, a.dac_counter, a.y0_q16, S.gs.contents.version, a.n_stage,
             a.ack_dropped, S.u_q, S.dac_prev, S.y0_q, list(S.xhat)[:n])
        return py, c

    def check(self, what, py_frames: list, n: int) -> list:
        self.calls += 1
        c_frames = [(f.id, bytes(f.data[:f.len])) for f in self.out[:n]]
        py_frames = [(i, bytes(d)) for i, d in py_frames]
        if c_frames != py_frames:
            raise Mismatch(f"call {self.calls} {what}: frames: Python {_show(py_frames)}, C {_show(c_frames)}")
        py, c = self.state()
        if py != c:
            diff = [(name, p, q) for name, p, q in zip(_STATE, py, c) if p != q]
            raise Mismatch(f"call {self.calls} {what}: state differs (name, Python, C): {diff}")
        for i, d in py_frames:
            key = ("frame", _kind(i, d))
            self.seen[key] = self.seen.get(key, 0) + 1
            if fr.DAC_BASE < i <= fr.DAC_BASE + fr.NODE_MAX:
                self.last_dac = struct.unpack_from("<H", d, 2)[0]
        return py_frames


_STATE = ("faults", "mode", "consecutive", "is_open", "open_sample", "started", "last_sample", "dac_counter",
          "y0_q16", "version", "staged", "acks_dropped", "u_q", "dac_prev", "y0_q", "xhat")


def _kind(arbitration_id: int, data: bytes) -> str:
    """'dac', 'dac held', 'dac safe' or 'emcy 0xFF10' ...: what a frame the unit sent is."""
    if fr.DAC_BASE < arbitration_id <= fr.DAC_BASE + fr.NODE_MAX:
        return "dac" + (" safe" if data[1] & 0x10 else "") + (" held" if data[1] & 0x20 else "")
    return f"emcy 0x{int.from_bytes(data[:2], 'little'):04X}"


def _show(frames) -> str:
    return "[" + ", ".join(f"{i:03X}#{d.hex()}" for i, d in frames) + "]"

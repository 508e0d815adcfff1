"""Build ``pid_loop.dbc`` (every frame of :mod:`contract.frames`, nodes 1..127) with cantools.

Run ``python -m fieldbus.dbc`` to regenerate the file; ``tests/test_dbc.py`` checks that
the committed file is what this builds and that cantools and the codec agree bit for bit.
PC side only: the chip never imports this module.
"""
from __future__ import annotations

import sys
from pathlib import Path

from cantools.database import Database, Message, Signal

from contract import frames as f

DBC_PATH = Path(__file__).resolve().parent.parent / "contract" / "pid_loop.dbc"


def _sig(name, start, length, comment="", signed=False):
    return Signal(name=name, start=start, length=length, byte_order="little_endian",
                  is_signed=signed, comment=comment or None)


def _pdo(name, frame_id, node, status_bits, last_name, last_comment, sender, receiver):
    sigs = [_sig("CRC", 0, 8, "E2E CRC-8 SAE J1850 over data id 0x%04X (lo, hi) and bytes 1..7"
                 % f.data_id(frame_id)),
            _sig("Counter", 8, 4, "E2E alive counter, 0..15 wrapping")]
    sigs += [_sig(bit_name, bit, 1, c) for bit_name, bit, c in status_bits]
    sigs += [_sig("Value", 16, 16, "converter counts"), _sig("Sample", 32, 16, "sample number mod 65536"),
             _sig(last_name, 48, 16, last_comment)]
    for s in sigs:
        s.receivers = [receiver]
    return Message(frame_id=frame_id, name=f"{name}_{node:03d}", length=8, signals=sigs, senders=[sender],
                   comment=f"loop {node}: E2E data id 0x{f.data_id(frame_id):04X}")


def build() -> Database:
    msgs = [Message(frame_id=f.SYNC_ID, name="SYNC", length=2, senders=["SYNC_PRODUCER"],
                    signals=[_sig("Sample", 0, 16, "sample number mod 65536")],
                    comment="CiA 301 SYNC; carries the 16-bit sample number")]
    for node in range(f.NODE_MIN, f.NODE_MAX + 1):
        msgs.append(_pdo("ADC", f.ADC_BASE + node, node,
                         [("Overrange", 12, "ADC over range"), ("SensorFault", 13, "sensor fault"),
                          ("AppliedValid", 14, "AppliedDac holds the DAC count applied")],
                         "AppliedDac", "DAC count the I/O node applies (0 unless AppliedValid)",
                         "PLANT_IO", "LOCAL_UNIT"))
        msgs.append(_pdo("DAC", f.DAC_BASE + node, node,
                         [("Safe", 12, "unit drives its safe output"), ("Held", 13, "output held (ADC fault)"),
                          ("Saturated", 14, "output at a limit")],
                         "GainSetVersion", "active gain-set version mod 65536", "LOCAL_UNIT", "PLANT_IO"))
        msgs.append(Message(frame_id=f.EMCY_BASE + node, name=f"EMCY_{node:03d}", length=8, senders=["LOCAL_UNIT"],
                            signals=[_sig("ErrorCode", 0, 16, "CiA 301 error code"),
                                     _sig("ErrorRegister", 16, 8), _sig("Faults", 24, 16, "fault count"),
                                     _sig("Sample", 40, 16), _sig("Mode", 56, 8, "0 normal, 1 hold, 2 safe")]))
        msgs.append(Message(frame_id=f.HEARTBEAT_BASE + node, name=f"HEARTBEAT_{node:03d}", length=1,
                            senders=["LOCAL_UNIT"], signals=[_sig("State", 0, 8, "NMT state")]))
    return Database(messages=msgs, version="modal-pid/can/1")


def main(argv=None) -> int:
    out = Path(argv[0]) if argv else DBC_PATH
    out.write_text(build().as_dbc_string())
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

"""The C E2E check, frame codec, SLCAN line protocol and the app's ADC-to-DAC path against contract/ and python-can."""
import ctypes as ct
import random
import sys
from pathlib import Path

import pytest

from contract import e2e, frames as fr
from contract.errors import FrameError
from contract.scaling import SETPOINT_SHIFT, setpoint_q
from local_unit import loop
from local_unit.fixed import align

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "firmware" / "tools"))
import fwharness as fw  # noqa: E402

KIND_ERRORS = {-6: "id", -4: "length", -1: "crc", -5: "field"}     # frames.h: minus the fault each counts as
FIELD = -5                      # FRAME_ERR_FIELD
KINDS = {0: fr.Sync, 1: fr.Emergency, 2: fr.Adc, 3: fr.Dac, 4: fr.Heartbeat}
STATUS = {"ok": 1, "some_lost": 2, "initial": 0, "repeated": 3, "wrong_sequence": 4, "wrong_crc": 5}


@pytest.fixture(scope="module")
def lib():
    fw.need(fw.HOST_TOOLS)
    return fw.load(4)


def test_crc8_j1850_has_the_standard_check_value(lib):
    assert lib.e2e_crc8(b"123456789", 9, 0xFF) == 0x4B == e2e.crc8_j1850(b"123456789")


def test_frame_crc_and_protect_match_contract_e2e_byte_for_byte(lib):
    rng = random.Random(1)
    for _ in range(2000):
        data_id, n = rng.getrandbits(16), rng.randint(1, 8)
        data = bytes(rng.getrandbits(8) for _ in range(n))
        assert lib.e2e_frame_crc(data_id, data, n) == e2e.frame_crc(data_id, data)
        if n >= 2:
            buf, ctr = ct.create_string_buffer(data, n), rng.getrandbits(8)
            lib.e2e_protect(data_id, buf, n, ctr)
            assert buf.raw == bytes(e2e.protect(data_id, bytearray(data), ctr))


def test_e2e_receiver_classifies_every_frame_as_contract_e2e_does(lib):
    rng = random.Random(2)
    for _ in range(200):
        data_id, max_delta = 0xD000 | rng.getrandbits(11), rng.randint(1, 14)
        rx_c, rx_p = lib.E2eRx(), e2e.E2EReceiver(data_id, max_delta)
        assert lib.e2e_rx_init(ct.byref(rx_c), data_id, max_delta) == 0
        ctr = rng.getrandbits(4)
        for _ in range(40):
            ctr = (ctr + rng.choice([0, 1, 1, 1, 2, 3, rng.randint(0, 15)])) & 0x0F
            data = e2e.protect(data_id, bytearray(rng.getrandbits(8) for _ in range(8)), ctr)
            if rng.random() < 0.1:
                data[rng.randrange(8)] ^= 1 << rng.randrange(8)
            n = rng.choice([8, 8, 8, 1, 0]) if rng.random() < 0.1 else 8
            got = lib.e2e_rx_check(ct.byref(rx_c), bytes(data[:n]), n)
            assert got == STATUS[rx_p.check(bytes(data[:n])).value]
            assert rx_c.lost == rx_p.lost


def test_e2e_receiver_refuses_a_max_delta_outside_1_to_14_as_python_does(lib):
    for bad in (0, 15):
        assert lib.e2e_rx_init(ct.byref(lib.E2eRx()), 0xD281, bad) == -1
        with pytest.raises(ValueError, match="max_delta: expected 1..14"):
            e2e.E2EReceiver(0xD281, bad)


def _random_frame(rng):
    node, sample = rng.randint(1, 127), rng.getrandbits(16)
    return rng.choice([
        fr.Sync(sample=sample),
        fr.Adc(node=node, value=rng.getrandbits(16), sample=sample, counter=rng.getrandbits(8),
               overrange=rng.random() < 0.3, sensor_fault=rng.random() < 0.3,
               applied=rng.choice([None, 0, rng.getrandbits(16)])),
        fr.Dac(node=node, value=rng.getrandbits(16), sample=sample, counter=rng.getrandbits(8),
               safe=rng.random() < 0.3, held=rng.random() < 0.3, saturated=rng.random() < 0.3,
               version=rng.getrandbits(16)),
        fr.Heartbeat(node=node, state=rng.choice([0, 4, 5, 0x7F, rng.randint(0, 0x7F)])),
        fr.Emergency(node=node, code=rng.getrandbits(16), register=rng.getrandbits(8),
                     faults=rng.choice([rng.getrandbits(16), rng.getrandbits(32)]), sample=sample,
                     mode=rng.getrandbits(8)),
    ])


def _to_c(lib, frame):
    f = lib.Frame()
    f.kind = next(k for k, cls in KINDS.items() if isinstance(frame, cls))
    f.node = getattr(frame, "node", 0)
    for name in ("sample", "value", "counter", "state", "mode", "code", "faults", "version"):
        if hasattr(frame, name):
            setattr(f, name, getattr(frame, name))
    if isinstance(frame, fr.Emergency):
        f.reg = frame.register
    if isinstance(frame, fr.Adc):
        f.version = frame.applied or 0
    f.status = sum(bit for flag, bit in (("overrange", 0x10), ("sensor_fault", 0x20), ("safe", 0x10),
                                        ("held", 0x20), ("saturated", 0x40)) if getattr(frame, flag, False))
    if isinstance(frame, fr.Adc) and frame.applied is not None:
        f.status |= 0x40
    return f


def _from_c(f):
    cls, node = KINDS[f.kind], f.node
    if cls is fr.Sync:
        return fr.Sync(sample=f.sample)
    if cls is fr.Heartbeat:
        return fr.Heartbeat(node=node, state=f.state)
    if cls is fr.Emergency:
        return fr.Emergency(node=node, code=f.code, register=f.reg, faults=f.faults, sample=f.sample, mode=f.mode)
    if cls is fr.Adc:
        return fr.Adc(node=node, value=f.value, sample=f.sample, counter=f.counter,
                      overrange=bool(f.status & 0x10), sensor_fault=bool(f.status & 0x20),
                      applied=f.version if f.status & 0x40 else None)
    return fr.Dac(node=node, value=f.value, sample=f.sample, counter=f.counter, safe=bool(f.status & 0x10),
                  held=bool(f.status & 0x20), saturated=bool(f.status & 0x40), version=f.version)


def test_encode_gives_the_same_id_and_bytes_as_contract_frames(lib):
    rng = random.Random(3)
    for _ in range(3000):
        frame = _random_frame(rng)
        out = lib.CanFrame()
        assert lib.frames_encode(ct.byref(_to_c(lib, frame)), ct.byref(out)) == 0
        cob, data = fr.encode(frame)
        assert (out.id, bytes(out.data[:out.len])) == (cob, data), frame


def test_encode_refuses_a_bad_node_or_heartbeat_state_as_contract_frames_does(lib):
    for frame in (fr.Adc(node=0, value=1, sample=1), fr.Dac(node=128, value=1, sample=1),
                  fr.Heartbeat(node=1, state=0x80), fr.Emergency(node=200, code=1)):
        with pytest.raises(FrameError, match="expected"):
            fr.encode(frame)
        assert lib.frames_encode(ct.byref(_to_c(lib, frame)), ct.byref(lib.CanFrame())) == FIELD


def _fuzz_input(rng):
    roll = rng.random()
    if roll < 0.5:               # a valid frame, maybe with a flipped bit or a wrong length
        cob, data = fr.encode(_random_frame(rng))
        data = bytearray(data)
        if data and rng.random() < 0.5:
            data[rng.randrange(len(data))] ^= 1 << rng.randrange(8)
        if rng.random() < 0.1:
            data = data + b"\x00" if rng.random() < 0.5 else data[:-1]
        return cob, bytes(data)
    edges = [0x000, 0x07F, 0x080, 0x081, 0x0FF, 0x100, 0x27F, 0x280, 0x281, 0x2FF, 0x300, 0x301, 0x37F,
             0x380, 0x6FF, 0x700, 0x701, 0x77F, 0x780, 0x7FF]
    cob = rng.choice(edges) if roll < 0.8 else rng.getrandbits(11)
    return cob, bytes(rng.getrandbits(8) for _ in range(rng.randint(0, 10)))


def test_decode_fuzz_accepts_and_rejects_as_contract_frames_does_with_the_same_error_kind(lib):
    rng = random.Random(4)
    seen = set()
    for _ in range(20000):
        cob, data = _fuzz_input(rng)
        check_crc = rng.random() < 0.8
        f = lib.Frame()
        rc = lib.frames_decode(cob, data, len(data), int(check_crc), ct.byref(f))
        try:
            want = fr.decode(cob, data, check_crc=check_crc)
        except FrameError as exc:
            assert KIND_ERRORS.get(rc) == exc.kind, (hex(cob), data.hex())
            seen.add(exc.kind)
            continue
        assert rc == 0 and _from_c(f) == want, (hex(cob), data.hex())
        seen.add(type(want).__name__)
    assert seen == {"id", "length", "crc", "field", "Sync", "Adc", "Dac", "Heartbeat", "Emergency"}


def _feed(lib, s, text):
    """Feed text to the SLCAN parser; (replies, frames) as python-can would read them."""
    replies, frames = b"", []
    for b in text.encode():
        f, reply = lib.CanFrame(), ct.create_string_buffer(8)
        if lib.slcan_feed(ct.byref(s), b, ct.byref(f), reply) == 1:
            frames.append((f.id, bytes(f.data[:f.len])))
        replies += reply.value
    return replies, frames


def test_slcan_answers_what_python_can_sends_on_open_and_parses_its_frames(lib):
    s = lib.Slcan()
    lib.slcan_init(ct.byref(s))
    # python-can slcanBus(bitrate=500000): close, bitrate, (empty data bitrate: not sent), open
    assert _feed(lib, s, "C\rS6\rO\r") == (b"\r\r\r", [])
    assert _feed(lib, s, "V\rN\r")[0] == b"V0101\rNFW01\r"
    rng = random.Random(5)
    for _ in range(200):
        cob, data = rng.getrandbits(11), bytes(rng.getrandbits(8) for _ in range(rng.randint(0, 8)))
        line = f"t{cob:03X}{len(data):d}" + data.hex().upper() + "\r"      # slcanBus.send's format
        assert _feed(lib, s, line) == (b"\r", [(cob, data)])
    assert _feed(lib, s, "S4\r") == (b"\a", [])          # no bitrate change while open
    assert _feed(lib, s, "T123456781AA\rr1230\rt12\rtXYZ0\r") == (b"\a\a\a\a", [])
    assert _feed(lib, s, "t" + "0" * 40 + "\r") == (b"\a", [])
    assert _feed(lib, s, "C\rt1230\r") == (b"\r\a", [])  # closed: frames refused


def test_slcan_formats_frames_as_python_can_parses_them(lib):
    rng = random.Random(6)
    for _ in range(200):
        f = lib.CanFrame()
        f.id, f.len = rng.getrandbits(11), rng.randint(0, 8)
        for i in range(f.len):
            f.data[i] = rng.getrandbits(8)
        out = ct.create_string_buffer(30)
        n = lib.slcan_format(ct.byref(f), out)
        text = out.value.decode()
        assert n == len(text) and text[0] == "t" and text.endswith("\r")
        # slcanBus._recv_internal: id = int(s[1:4], 16), dlc = int(s[4]), data = fromhex(s[5:5 + 2 dlc])
        dlc = int(text[4])
        assert (int(text[1:4], 16), dlc, bytes.fromhex(text[5:5 + 2 * dlc])) == (f.id, f.len, bytes(f.data[:f.len]))


def test_app_answers_adc_frames_without_sync_with_the_dac_frames_of_local_unit_loop(lib):
    from loophelpers import paper_gainset
    gs = paper_gainset("r02")
    cgs = lib.gainset(gs)
    app = lib.App()
    y0_q16 = setpoint_q(1.0, gs.y_lsb, SETPOINT_SHIFT)
    y0_q = align(y0_q16, SETPOINT_SHIFT, gs.sX)
    assert lib.app_init(ct.byref(app), gs.node, ct.byref(cgs), y0_q16, 3) == 0
    s = loop.LoopQ31()
    loop.init(s, gs)
    loop.set_setpoint(s, y0_q)
    rng = random.Random(7)
    counter = 0
    for l in range(100):
        adc = min(max(gs.adc_zero + int(300 * (1 - 0.97 ** l)) + rng.randint(-2, 2), 0), 4095)
        cob, data = fr.encode(fr.Adc(node=gs.node, value=adc, sample=l, counter=l))
        outs = (lib.CanFrame * 3)()
        assert lib.app_on_frame(ct.byref(app), ct.byref(lib.CanFrame(cob, 8, (ct.c_uint8 * 8)(*data))), outs) == 1
        out = outs[0]
        dac = loop.step(s, adc)
        want = fr.encode(fr.Dac(node=gs.node, value=dac, sample=l, counter=counter, version=gs.version,
                                saturated=s.u_q in (s.u_min_q, s.u_max_q)))
        counter = (counter + 1) & 0x0F
        assert (out.id, bytes(out.data[:out.len])) == want
    cob, data = fr.encode(fr.Adc(node=gs.node, value=1, sample=100, counter=99))      # a replayed counter
    data = bytes(data)
    assert lib.app_on_frame(ct.byref(app), ct.byref(lib.CanFrame(cob, 8, (ct.c_uint8 * 8)(*data))),
                            (lib.CanFrame * 3)()) == 0

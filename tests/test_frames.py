"""The CAN frame codec and its E2E protection (contract.frames, contract.e2e)."""
import pytest

from faults.oracle import crc8_j1850 as crc8_by_the_spec   # bit by bit, from the standard, not the codec

from contract import frames as fr
from contract.e2e import crc8_j1850, frame_crc
from contract.errors import FrameError


def _flip_crc(data: bytes) -> bytes:
    return bytes([data[0] ^ 0x01]) + data[1:]


@pytest.mark.parametrize("frame", [
    fr.Sync(sample=0), fr.Sync(sample=65535),
    fr.Adc(node=1, value=4095, sample=12, counter=7, overrange=True),
    fr.Adc(node=127, value=0, sample=65535, counter=15, sensor_fault=True),
    fr.Adc(node=3, value=17, sample=9, counter=1, applied=0), fr.Adc(node=3, value=17, sample=9, applied=65535),
    fr.Dac(node=5, value=2048, sample=3, counter=2, safe=True, held=True, saturated=True, version=0xBEEF),
    fr.Heartbeat(node=9, state=fr.NMT_OPERATIONAL),
    fr.Emergency(node=4, code=fr.EMCY_SAFE_OUTPUT, register=0x11, faults=3, sample=40, mode=fr.MODE_SAFE),
])
def test_every_frame_round_trips_through_the_codec(frame):
    assert fr.decode(*fr.encode(frame)) == frame


def test_crc8_j1850_has_the_check_value_of_the_standard():
    assert crc8_by_the_spec(b"123456789") == 0x4B       # the catalogued check value of CRC-8/SAE-J1850
    assert crc8_j1850(b"123456789") == 0x4B


GOLDEN = [
    (fr.Sync(sample=0x1234), 0x080, bytes([
        0x34, 0x12,             # sample 0x1234, little-endian
    ])),
    (fr.Adc(node=1, value=2048, sample=0x0102, counter=5, overrange=True), 0x281, bytes([
        0x7E,                   # CRC-8 J1850 over 81 D2 (data id 0xD281, low byte first) and bytes 1..7
        0x15,                   # counter 5 in bits 0-3, overrange bit 4 (0x10)
        0x00, 0x08,             # value 2048 = 0x0800
        0x02, 0x01,             # sample 0x0102
        0x00, 0x00,             # applied DAC: not reported (bit 6 clear), 0
    ])),
    (fr.Adc(node=2, value=0x0123, sample=0x0010, counter=9, applied=2047), 0x282, bytes([
        0x6D,                   # CRC-8 J1850 over 82 D2 (data id 0xD282) and bytes 1..7
        0x49,                   # counter 9 in bits 0-3, applied-valid bit 6 (0x40)
        0x23, 0x01,             # value 0x0123
        0x10, 0x00,             # sample 0x0010
        0xFF, 0x07,             # applied DAC 2047 = 0x07FF: the count the I/O node holds
    ])),
    (fr.Dac(node=3, value=0x0ABC, sample=7, counter=15, held=True, version=0xBEEF), 0x303, bytes([
        0x81,                   # CRC-8 J1850 over 03 D3 (data id 0xD303) and bytes 1..7
        0x2F,                   # counter 15, held bit 5 (0x20)
        0xBC, 0x0A,             # value 0x0ABC
        0x07, 0x00,             # sample 7
        0xEF, 0xBE,             # version 0xBEEF
    ])),
    (fr.Heartbeat(node=9, state=fr.NMT_OPERATIONAL), 0x709, bytes([
        0x05,                   # NMT operational
    ])),
    (fr.Emergency(node=4, code=fr.EMCY_SAFE_OUTPUT, register=0x11, faults=3, sample=40, mode=fr.MODE_SAFE), 0x084,
     bytes([
         0x10, 0xFF,            # code 0xFF10
         0x11,                  # error register
         0x03, 0x00,            # fault count 3
         0x28, 0x00,            # sample 40
         0x02,                  # mode safe
     ])),
]


@pytest.mark.parametrize("frame, arbitration_id, data", GOLDEN, ids=lambda v: type(v).__name__)
def test_each_frame_kind_encodes_to_its_hand_written_bytes(frame, arbitration_id, data):
    if arbitration_id in (0x281, 0x282, 0x303):
        assert data[0] == crc8_by_the_spec(bytes([arbitration_id & 0xFF, 0xD0 | arbitration_id >> 8]) + data[1:])
    assert fr.encode(frame) == (arbitration_id, data)
    assert fr.decode(arbitration_id, data) == frame


@pytest.mark.parametrize("last, s16, expected", [
    (-1, 0, 0), (-1, 40000, 40000),             # before any sample: the number as it comes
    (4, 5, 5), (4, 9, 9),                      # ahead, gaps allowed
    (0xFFFE, 0xFFFF, 0xFFFF), (0xFFFF, 0, 0x10000), (0x1FFFF, 3, 0x20003),   # across the wrap
    (10, 10, 10 + 0x10000), (100, 0, 0x10000),  # never back: a past number is the next wrap's
])
def test_extend_sample_counts_forward_from_the_last_closed_sample(last, s16, expected):
    assert fr.extend_sample(last, s16) == expected


@pytest.mark.parametrize("last, s16, expected", [
    (-1, 40000, 40000),                          # before any sample: every number is ahead
    (20, 21, 21), (20, 20 + 0x7FFF, 20 + 0x7FFF),  # ahead by less than half the range
    (20, 20 + 0x8000, None), (20, 19, None), (20, 20, None), (20, 5, None),   # half away or past
    (0xFFFF, 3, 0x10003),                        # across the wrap
])
def test_sample_ahead_refuses_a_past_number_or_one_half_the_range_away(last, s16, expected):
    assert fr.sample_ahead(last, s16) == expected


def test_frame_error_takes_its_kind_in_the_constructor():
    err = FrameError("ADC frame 0x281: expected 8 data bytes, found 7", kind="length")
    assert (str(err), err.kind) == ("ADC frame 0x281: expected 8 data bytes, found 7", "length")
    assert FrameError("x").kind == "field" and isinstance(err, ValueError)


def test_decode_rejects_an_unknown_id():
    with pytest.raises(FrameError, match="unknown CAN id 0x123") as exc:
        fr.decode(0x123, bytes(8))
    assert exc.value.kind == "id"


@pytest.mark.parametrize("arbitration_id, length", [(0x080, 3), (0x281, 7), (0x301, 9), (0x701, 0), (0x081, 6)])
def test_decode_rejects_a_wrong_length_naming_expected_and_found(arbitration_id, length):
    with pytest.raises(FrameError, match=f"expected \\d data bytes, found {length}") as exc:
        fr.decode(arbitration_id, bytes(length))
    assert exc.value.kind == "length"


def test_decode_rejects_a_corrupt_crc():
    i, d = fr.encode(fr.Adc(node=1, value=100, sample=1))
    with pytest.raises(FrameError, match="CRC 0x.. does not match") as exc:
        fr.decode(i, _flip_crc(d))
    assert exc.value.kind == "crc"


def test_a_frame_on_another_nodes_id_fails_its_crc():
    _, d = fr.encode(fr.Adc(node=1, value=100, sample=1))
    with pytest.raises(FrameError, match="CRC"):
        fr.decode(fr.ADC_BASE + 2, d)


@pytest.mark.parametrize("byte, value", [(6, 0x01), (7, 0x80), (1, 0x80)])
def test_decode_rejects_reserved_adc_bits(byte, value):
    i, d = fr.encode(fr.Adc(node=1, value=100, sample=1))
    data = bytearray(d)
    data[byte] |= value            # bytes 6-7 without the applied-valid bit, or status bit 7
    data[0] = frame_crc(fr.data_id(i), data)
    with pytest.raises(FrameError, match="reserved bits set") as exc:
        fr.decode(i, bytes(data))
    assert exc.value.kind == "field"


def test_a_bit_flipped_frame_with_reserved_bits_is_a_crc_fault_first():
    i, d = fr.encode(fr.Adc(node=1, value=100, sample=1))
    with pytest.raises(FrameError, match="CRC") as exc:
        fr.decode(i, d[:7] + bytes([d[7] ^ 0x10]))
    assert exc.value.kind == "crc"


def test_encode_rejects_an_applied_dac_outside_u16():
    with pytest.raises(FrameError, match="adc applied dac: expected an integer 0..65535, found -1"):
        fr.encode(fr.Adc(node=1, value=0, sample=0, applied=-1))


def test_decode_rejects_reserved_dac_status_bit():
    i, d = fr.encode(fr.Dac(node=1, value=100, sample=1))
    data = bytearray(d)
    data[1] |= 0x80
    data[0] = frame_crc(fr.data_id(i), data)
    with pytest.raises(FrameError, match="reserved status bit 7"):
        fr.decode(i, bytes(data))


@pytest.mark.parametrize("bad", [0, 128, True, "1"])
def test_encode_rejects_a_node_outside_1_to_127(bad):
    with pytest.raises(FrameError, match="node id: expected an integer 1..127"):
        fr.encode(fr.Adc(node=bad, value=0, sample=0))


def test_encode_rejects_a_value_outside_u16():
    with pytest.raises(FrameError, match="adc value: expected an integer 0..65535, found 70000"):
        fr.encode(fr.Adc(node=1, value=70000, sample=0))


def test_kind_of_names_kind_and_node():
    assert fr.kind_of(0x080) == ("sync", 0)
    assert fr.kind_of(0x285) == ("adc", 5)
    assert fr.kind_of(0x37F) == ("dac", 127)
    assert fr.kind_of(0x701) == ("heartbeat", 1)
    assert fr.kind_of(0x0FF) == ("emcy", 127)

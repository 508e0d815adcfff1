"""pid_loop.dbc agrees with fieldbus.dbc and, bit for bit, with the codec (cantools)."""
import random

import cantools
import pytest

from fieldbus import dbc
from contract import frames as fr


@pytest.fixture(scope="module")
def db():
    return cantools.database.load_file(str(dbc.DBC_PATH))


def test_committed_dbc_is_what_contract_dbc_builds():
    with open(dbc.DBC_PATH, newline="") as fh:
        assert fh.read() == dbc.build().as_dbc_string()


def test_dbc_has_every_frame_of_every_node(db):
    ids = {m.frame_id for m in db.messages}
    assert fr.SYNC_ID in ids
    for node in range(fr.NODE_MIN, fr.NODE_MAX + 1):
        assert {fr.ADC_BASE + node, fr.DAC_BASE + node, fr.EMCY_BASE + node, fr.HEARTBEAT_BASE + node} <= ids


def _random_frames(rng, node):
    yield (fr.Adc(node=node, value=rng.randrange(1 << 16), sample=rng.randrange(1 << 16),
                  counter=rng.randrange(16), overrange=rng.random() < 0.5, sensor_fault=rng.random() < 0.5,
                  applied=rng.choice([None, 0, rng.randrange(1 << 16)])),
           lambda f, d: {"Value": f.value, "Sample": f.sample, "Counter": f.counter, "Overrange": int(f.overrange),
                         "SensorFault": int(f.sensor_fault), "AppliedValid": int(f.applied is not None),
                         "AppliedDac": f.applied or 0, "CRC": d[0]})
    yield (fr.Dac(node=node, value=rng.randrange(1 << 16), sample=rng.randrange(1 << 16), counter=rng.randrange(16),
                  safe=rng.random() < 0.5, held=rng.random() < 0.5, saturated=rng.random() < 0.5,
                  version=rng.randrange(1 << 16)),
           lambda f, d: {"Value": f.value, "Sample": f.sample, "Counter": f.counter, "Safe": int(f.safe),
                         "Held": int(f.held), "Saturated": int(f.saturated), "GainSetVersion": f.version,
                         "CRC": d[0]})
    yield (fr.Emergency(node=node, code=rng.randrange(1 << 16), register=rng.randrange(256),
                        faults=rng.randrange(1 << 16), sample=rng.randrange(1 << 16), mode=rng.randrange(3)),
           lambda f, d: {"ErrorCode": f.code, "ErrorRegister": f.register, "Faults": f.faults, "Sample": f.sample,
                         "Mode": f.mode})
    yield (fr.Heartbeat(node=node, state=rng.choice([0, 4, 5, 0x7F])), lambda f, d: {"State": f.state})


def test_cantools_decodes_the_codecs_frames_to_the_same_fields(db):
    rng = random.Random(1997)
    for node in range(fr.NODE_MIN, fr.NODE_MAX + 1):
        for frame, fields in _random_frames(rng, node):
            arbitration_id, data = fr.encode(frame)
            assert db.decode_message(arbitration_id, data, decode_choices=False) == fields(frame, data)
        sync = fr.Sync(sample=rng.randrange(1 << 16))
        assert db.decode_message(*fr.encode(sync)) == {"Sample": sync.sample}


def test_cantools_encoded_adc_with_the_codecs_crc_decodes_in_the_codec(db):
    rng = random.Random(7)
    for node in rng.sample(range(1, 128), 10):
        ref = fr.Adc(node=node, value=rng.randrange(4096), sample=rng.randrange(1 << 16), counter=rng.randrange(16),
                     applied=rng.randrange(4096))
        arbitration_id, data = fr.encode(ref)
        msg = db.get_message_by_frame_id(arbitration_id)
        again = msg.encode(db.decode_message(arbitration_id, data))
        assert fr.decode(arbitration_id, again) == ref

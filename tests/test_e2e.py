"""End-to-end protection of the PDOs (contract.e2e): the CRC, the alive counter and a window that follows the outage."""
import pytest

from contract import frames as fr
from contract.e2e import LOST_MAX, E2EReceiver, E2EStatus


def _flip_crc(data: bytes) -> bytes:
    return bytes([data[0] ^ 0x01]) + data[1:]


def _adc(counter, node=1):
    return fr.encode(fr.Adc(node=node, value=10, sample=counter, counter=counter))[1]


def test_e2e_receiver_tells_every_status_apart():
    rx = E2EReceiver(fr.data_id(fr.ADC_BASE + 1), max_delta=3)
    assert rx.check(_adc(0)) is E2EStatus.INITIAL
    assert rx.check(_adc(1)) is E2EStatus.OK
    assert rx.check(_adc(1)) is E2EStatus.REPEATED
    assert rx.check(_adc(3)) is E2EStatus.OK_SOME_LOST and rx.lost == 1
    assert rx.check(_adc(10)) is E2EStatus.WRONG_SEQUENCE
    assert rx.check(_adc(11)) is E2EStatus.OK          # resynchronised
    assert rx.check(_flip_crc(_adc(12))) is E2EStatus.WRONG_CRC
    assert rx.check(_adc(12)) is E2EStatus.OK          # a bad CRC does not move the counter


def test_e2e_counter_wraps_mod_16():
    rx = E2EReceiver(fr.data_id(fr.ADC_BASE + 1))
    statuses = [rx.check(_adc(k & 0x0F)) for k in range(40)]
    assert statuses[0] is E2EStatus.INITIAL and all(s is E2EStatus.OK for s in statuses[1:])


def test_e2e_rejects_a_frame_for_another_data_id():
    rx = E2EReceiver(fr.data_id(fr.ADC_BASE + 1))
    assert rx.check(_adc(0, node=2)) is E2EStatus.WRONG_CRC


def test_e2e_lost_count_saturates_instead_of_growing_without_bound():
    rx = E2EReceiver(fr.data_id(fr.ADC_BASE + 1), max_delta=3)
    rx.check(_adc(0))
    rx.lost = LOST_MAX - 1
    assert rx.check(_adc(3)) is E2EStatus.OK_SOME_LOST and rx.lost == LOST_MAX


@pytest.mark.parametrize("span", range(1, 40))
def test_the_window_follows_the_outage_a_frame_span_samples_on_is_taken_with_span_minus_one_lost(span):
    rx = E2EReceiver(fr.data_id(fr.ADC_BASE + 1), max_delta=3)
    rx.check(_adc(0))
    expected = E2EStatus.OK if span == 1 else E2EStatus.OK_SOME_LOST
    assert rx.check(_adc(span & 0x0F), span=span) is expected and rx.lost == span - 1


@pytest.mark.parametrize("span, delta", [(1, 4), (4, 5), (2, 15), (15, 0)])
def test_a_counter_beyond_what_the_outage_explains_is_a_wrong_sequence(span, delta):
    rx = E2EReceiver(fr.data_id(fr.ADC_BASE + 1), max_delta=3)
    rx.check(_adc(0))
    status = rx.classify(_adc(delta), span=span)
    assert status is (E2EStatus.REPEATED if delta == 0 else E2EStatus.WRONG_SEQUENCE)


def test_from_sixteen_samples_on_any_counter_is_taken_and_the_samples_count_the_loss():
    rx = E2EReceiver(fr.data_id(fr.ADC_BASE + 1))
    rx.check(_adc(5))
    assert rx.check(_adc(5), span=16) is E2EStatus.OK_SOME_LOST and rx.lost == 15
    assert rx.check(_adc(9), span=100) is E2EStatus.OK_SOME_LOST and rx.lost == 15 + 99


def test_classify_changes_nothing_until_the_frame_is_accepted():
    rx = E2EReceiver(fr.data_id(fr.ADC_BASE + 1))
    rx.check(_adc(0))
    for _ in range(3):
        assert rx.classify(_adc(1)) is E2EStatus.OK           # looked at, not taken: still the next one
    assert (rx.last, rx.lost) == (0, 0)
    rx.accept(_adc(1))
    assert rx.classify(_adc(1)) is E2EStatus.REPEATED and rx.last == 1


def test_a_counter_jump_within_max_delta_counts_the_frames_the_counter_says_were_lost():
    rx = E2EReceiver(fr.data_id(fr.ADC_BASE + 1), max_delta=3)
    rx.check(_adc(0))
    assert rx.check(_adc(3), span=1) is E2EStatus.OK_SOME_LOST and rx.lost == 2


@pytest.mark.parametrize("bad", [0, 15, True])
def test_max_delta_outside_1_to_14_is_refused(bad):
    with pytest.raises(ValueError, match=f"max_delta: expected 1..14, found {bad!r}"):
        E2EReceiver(0xD281, max_delta=bad)


@pytest.mark.parametrize("bad", [0, -1, 1.5, True])
def test_a_span_that_is_not_a_sample_count_is_refused(bad):
    rx = E2EReceiver(0xD281)
    with pytest.raises(ValueError, match=f"span: expected an integer >= 1, found {bad!r}"):
        rx.classify(_adc(0), span=bad)


def test_reset_forgets_the_counter_so_a_restarted_sender_starts_initial():
    rx = E2EReceiver(fr.data_id(fr.ADC_BASE + 1))
    rx.check(_adc(0))
    rx.check(_adc(2))
    rx.reset()
    assert rx.check(_adc(9)) is E2EStatus.INITIAL and rx.lost == 1

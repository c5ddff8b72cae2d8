"""Beast and AVR framing: escapes, the three Beast types, reads split anywhere, corrupt
messages skipped and counted; the 12 MHz counter -> UTC mapping."""
import pytest

from shepf_ros.io.adsb.avr import AvrReader, parse_line
from shepf_ros.io.adsb.beast import MODE_AC, MODE_S_LONG, MODE_S_SHORT, BeastReader, encode
from shepf_ros.io.adsb.clock import CounterClock

LONG = bytes.fromhex("8d4840d6202cc371c32ce0576098")
SHORT = bytes.fromhex("5d4840d6a11a1a")  # two 0x1a data bytes: escaped on the wire
MODE_AC_DATA = bytes.fromhex("1a21")


def _stream():
    return (encode(LONG, 0x1A1A1A000001, 0x1A) + encode(SHORT, 12_000_000, 200)
            + encode(MODE_AC_DATA, 12_000_001, 5))


def test_escapes_and_the_three_types():
    raw = _stream()
    assert raw.count(b"\x1a\x1a") >= 4  # counter, signal and data bytes were escaped
    msgs = BeastReader().feed(raw)
    expected = [(MODE_S_LONG, LONG), (MODE_S_SHORT, SHORT), (MODE_AC, MODE_AC_DATA)]
    assert [(m.kind, m.data) for m in msgs] == expected
    assert msgs[0].counter == 0x1A1A1A000001 and msgs[0].signal == 0x1A
    assert msgs[1].counter == 12_000_000 and msgs[1].signal == 200


@pytest.mark.parametrize("step", [1, 2, 3, 5, 7])
def test_split_reads_give_the_same_messages(step):
    raw = _stream() * 3
    whole = BeastReader().feed(raw)
    reader = BeastReader()
    parts = [m for i in range(0, len(raw), step) for m in reader.feed(raw[i:i + step])]
    assert parts == whole and len(parts) == 9 and reader.corrupt == 0


def test_corrupt_messages_are_skipped_and_counted():
    good = encode(LONG, 1, 1)
    truncated = good[:10]  # cut short: the next message's 0x1a starts inside it
    unknown_type = b"\x1a\x39" + bytes(10)
    reader = BeastReader()
    msgs = reader.feed(b"\x00\x01garbage" + truncated + good + unknown_type + good)
    assert [m.data for m in msgs] == [LONG, LONG]
    assert reader.corrupt == 2 and reader.skipped >= 9


def test_encode_refuses_other_lengths():
    with pytest.raises(ValueError, match="2, 7 or 14"):
        encode(b"\x00" * 5, 0)


def test_avr_lines_mlat_and_split():
    assert parse_line("*8d4840d6202cc371c32ce0576098;").counter is None
    mlat = parse_line("@0000000a0b0c8D4840D6202CC371C32CE0576098;")
    assert mlat.counter == 0x0A0B0C and mlat.hex == LONG.hex()
    assert parse_line("*8d4840d6;") is None and parse_line("garbage") is None
    raw = b"*8d4840d6202cc371c32ce0576098;\r\nnoise\n@0000000a0b0c5d4840d6a11a1a;\n*8d48"
    reader = AvrReader()
    msgs = [m for i in range(len(raw)) for m in reader.feed(raw[i:i + 1])]
    assert [m.hex for m in msgs] == [LONG.hex(), SHORT.hex()] and reader.corrupt == 1


def test_counter_clock_keeps_receiver_spacing_and_resyncs():
    clock = CounterClock(resync_s=5.0)
    assert clock.stamp(12_000_000, 1000.0) == 1000.0
    # network delays do not move the stamps: 0.5 s of ticks is 0.5 s whatever the arrival
    assert clock.stamp(18_000_000, 1000.9) == pytest.approx(1000.5)
    assert clock.stamp(6_000_000, 2000.0) == 2000.0  # counter went back: receiver restarted
    assert clock.stamp(6_000_000 + 12_000_000 * 100, 2010.0) == 2010.0  # 90 s skew > 5 s: re-anchored
    assert clock.resyncs == 2
    off = CounterClock()  # resync_s 0: a fast replay keeps the counter's time
    off.stamp(0, 0.0)
    assert off.stamp(12_000_000 * 100, 10.0) == pytest.approx(100.0)

"""Protocol 2.0 framing: e-manual packet examples, stuffing, and a fuzzed stream parser."""
import random

import pytest

from tentacle_sim import protocol as p


def h(text):
    return bytes(int(x, 16) for x in text.split())


# (packet, source) from the ROBOTIS e-manual, Protocol 2.0 instruction examples
MANUAL_PACKETS = [
    h("FF FF FD 00 01 03 00 01 19 4E"),                                # PING ID 1
    h("FF FF FD 00 01 07 00 55 00 06 04 26 65 5D"),                    # its status: model 1030, fw 38
    h("FF FF FD 00 01 07 00 02 84 00 04 00 1D 15"),                    # READ 132, 4 bytes
    h("FF FF FD 00 01 08 00 55 00 A6 00 00 00 8C C0"),                 # its status: 166
    h("FF FF FD 00 01 09 00 03 74 00 00 02 00 00 CA 89"),              # WRITE 512 to 116
    h("FF FF FD 00 FE 09 00 82 84 00 04 00 01 02 CE FA"),              # SYNC_READ
    h("FF FF FD 00 FE 11 00 83 74 00 04 00 01 96 00 00 00 02 AA 00 00 00 82 87"),  # SYNC_WRITE
    h("FF FF FD 00 FE 0D 00 92 01 90 00 02 00 02 92 00 01 00 1A 05"),  # BULK_READ
]


@pytest.mark.parametrize("packet", MANUAL_PACKETS)
def test_crc_of_manual_examples(packet):
    assert p.crc16(packet[:-2]) == packet[-2] | packet[-1] << 8


def test_builders_reproduce_manual_examples():
    assert p.instruction_packet(1, p.PING) == MANUAL_PACKETS[0]
    assert p.status_packet(1, 0, h("06 04 26")) == MANUAL_PACKETS[1]
    assert p.instruction_packet(1, p.READ, h("84 00 04 00")) == MANUAL_PACKETS[2]
    assert p.instruction_packet(0xFE, p.SYNC_WRITE, MANUAL_PACKETS[6][8:-2]) == MANUAL_PACKETS[6]


def test_fast_sync_read_status_matches_manual():
    # e-manual: IDs 3, 7, 4 reply 166, 2079, 1023 to a Fast Sync Read of 132 (4 bytes)
    packet = p.fast_status_packet([(0, 3, (166).to_bytes(4, "little")), (0, 7, (2079).to_bytes(4, "little")),
                                   (0, 4, (1023).to_bytes(4, "little"))])
    assert packet == h("FF FF FD 00 FE 19 00 55 00 03 A6 00 00 00 84 08 00 07 1F 08 00 00 16 CA "
                       "00 04 FF 03 00 00 D1 9E")


def test_stuffing():
    body = h("03 10 00 FF FF FD 01 FF FF FD")
    stuffed = p.stuff(body)
    assert stuffed == h("03 10 00 FF FF FD FD 01 FF FF FD FD")
    assert p.unstuff(stuffed) == body
    packet = p.instruction_packet(1, p.WRITE, h("84 00 FF FF FD FF"))
    assert packet[5] == 10 and b"\xff\xff\xfd\xfd" in packet  # LEN counts the stuffed byte
    (event,) = p.PacketParser().feed(packet)
    assert event.params == h("84 00 FF FF FD FF")


def test_parser_resyncs_after_noise_and_bad_crc():
    good = p.instruction_packet(2, p.PING)
    bad = bytearray(p.instruction_packet(1, p.READ, h("84 00 04 00")))
    bad[9] ^= 0x40
    parser = p.PacketParser()
    events = []
    for b in b"\x00\xff\x13" + bytes(bad) + b"\xff\xff" + good:
        events += parser.feed(bytes([b]))  # one byte at a time
    assert isinstance(events[0], p.CrcMismatch) and events[0].packet_id == 1
    assert isinstance(events[-1], p.Packet) and events[-1].packet_id == 2 and events[-1].name == "PING"


def _random_packet(rng):
    pid = rng.choice([0, 1, 2, 7, 0xFC, 0xFE])
    params = bytes(rng.choice([0x00, 0xFF, 0xFD, 0x55, rng.randrange(256)]) for _ in range(rng.randrange(0, 30)))
    if rng.random() < 0.3:
        params += b"\xff\xff\xfd"
    if rng.random() < 0.5:
        return p.status_packet(pid if pid != 0xFE else 1, rng.randrange(256), params), pid != 0xFE
    return p.instruction_packet(pid, rng.choice([1, 2, 3, 0x82, 0x83, 0x8A]), params), True


@pytest.mark.parametrize("seed", range(6))
def test_fuzz_parser(seed):
    """Random packets between random noise, some corrupted, fed in random chunks: the
    parser never raises, reports no frame whose CRC is wrong as valid, and recovers every
    intact packet that no noise or corruption touched, in order."""
    rng = random.Random(seed)
    for _ in range(150):
        stream, intact = bytearray(), []
        for _ in range(rng.randrange(1, 8)):
            if rng.random() < 0.4:
                stream += bytes(rng.choice([0xFF, 0xFD, 0x00, rng.randrange(256)]) for _ in range(rng.randrange(1, 12)))
                stream += b"\x00" * 3  # noise ends clearly (a noise tail cannot form a header)
            packet, _ = _random_packet(rng)
            if rng.random() < 0.2:
                damaged = bytearray(packet)
                damaged[rng.randrange(len(damaged))] ^= rng.randrange(1, 256)
                stream += damaged + b"\x00" * 3
            else:
                stream += packet
                intact.append(packet)
        # a damaged LEN may hold the parser waiting for bytes that the next traffic brings
        stream += bytes(p.MAX_PACKET_LENGTH + 8)
        parser = p.PacketParser()
        events = []
        k = 0
        while k < len(stream):
            n = rng.randrange(1, 16) if k < len(stream) - p.MAX_PACKET_LENGTH else len(stream)
            events += parser.feed(bytes(stream[k:k + n]))
            k += n
        for e in events:
            assert p.crc16(e.raw[:-2]) == (e.raw[-2] | e.raw[-1] << 8) or isinstance(e, p.CrcMismatch)
        got = [e.raw for e in events if isinstance(e, p.Packet)]
        it = iter(got)
        assert all(any(g == want for g in it) for want in intact)


def test_wire_time():
    assert p.wire_time(100, 1_000_000) == pytest.approx(1e-3)
    assert p.wire_time(576, 57600) == pytest.approx(0.1)

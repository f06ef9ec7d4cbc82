"""SCIP 2.0 codec against the specification's vectors and real transcripts."""

from __future__ import annotations

import numpy as np
import pytest

from recorders.protocols.scip2 import (
    DeviceParameters,
    ReplyFramer,
    ScanRequest,
    ScipChecksumError,
    ScipFormatError,
    checksum,
    decode_scan,
    decode_value,
    decode_values,
    encode_scan,
    encode_value,
    encode_values,
    find_reply,
    info_line,
    parse_info,
    parse_reply,
    ranges_to_metres,
    seal,
    seal_data,
    unseal,
)

GD_VECTOR = b"GD0384038601\n00P\n4]J7B\n0?X00C1Dh7\n\n"
TM1_VECTOR = b"TM1\n00P\nm2@0?\n\n"
PP_TRANSCRIPT = (b"PP\n00P\nMODL:URG-04LX(Hokuyo Automatic Co.,Ltd.);N\nDMIN:20;4\nDMAX:5600;_\n"
                 b"ARES:1024;\\\nAMIN:44;7\nAMAX:725;o\nAFRT:384;6\nSCAN:600;e\n\n")


def test_checksum_of_hokuyo_and_status_lines():
    assert chr(checksum(b"Hokuyo")) == "o"
    for line in (b"00P", b"99b", b"0Ee", b"10Q"):
        assert seal(line[:2]) == line
        assert unseal(line, "status") == line[:2]


def test_checksum_mismatch_is_reported():
    with pytest.raises(ScipChecksumError, match="expected 'P'"):
        unseal(b"00Q", "status")


@pytest.mark.parametrize(("chars", "value"), [(b"CB", 1234), (b"1Dh", 5432),
                                              (b"m2@0", 16_000_000)])
def test_character_encoding_vectors(chars, value):
    assert decode_value(chars) == value
    assert encode_value(value, len(chars)) == chars


def test_values_round_trip_vectorised():
    values = np.array([0, 19, 20, 1000, 5432, 262_143])
    chars = encode_values(values, 3)
    assert chars == b"".join(encode_value(int(v), 3) for v in values)
    np.testing.assert_array_equal(decode_values(chars, 3), values)


def test_bytes_outside_the_character_range_are_refused():
    with pytest.raises(ScipFormatError):
        decode_value(b"\x10AB")
    with pytest.raises(ScipFormatError):
        decode_values(b"0?\x7f", 3)


def test_gd_vector_decodes_to_timestamp_and_ranges_with_an_error_code():
    block = GD_VECTOR[:-2]
    reply = parse_reply(block)
    assert reply.echo == b"GD0384038601"
    assert reply.status == b"00"
    request = ScanRequest.parse(reply.echo)
    assert request == ScanRequest("GD", 384, 386, 1)
    timestamp, ranges = decode_scan(reply, request)
    assert timestamp == 1_234_567
    assert ranges.tolist() == [1000, 19, 5432]
    metres = ranges_to_metres(ranges)
    assert metres[0] == pytest.approx(1.0) and np.isnan(metres[1])
    assert metres[2] == pytest.approx(5.432)


def test_gd_vector_is_what_the_encoder_writes():
    request = ScanRequest("GD", 384, 386, 1)
    assert encode_scan(request, b"00", 1_234_567, np.array([1000, 19, 5432])) == GD_VECTOR


def test_error_code_zero_is_no_return_and_others_are_invalid():
    metres = ranges_to_metres(np.array([0, 1, 2, 7, 9, 18, 19, 20]))
    assert np.isposinf(metres[0])
    assert np.isnan(metres[1:7]).all()
    assert metres[7] == pytest.approx(0.020)


def test_tm1_vector():
    reply = parse_reply(TM1_VECTOR[:-2])
    assert reply.status == b"00"
    assert decode_value(unseal(reply.lines[0], "time")) == 16_000_000


def test_full_scan_is_31_lines_of_64_and_one_of_62():
    request = ScanRequest("GD", 44, 725, 1)
    assert request.n_values == 682
    lines = seal_data(encode_values(np.full(682, 1000), 3))
    assert [len(line) - 1 for line in lines] == [64] * 31 + [62]


def test_data_line_checksum_error_names_the_line():
    request = ScanRequest("GD", 44, 725, 1)
    data = bytearray(encode_scan(request, b"00", 5, np.arange(682) + 20))
    data[20 + 65 * 3 + 10] ^= 0x01  # inside data line 4
    with pytest.raises(ScipChecksumError, match="data line 4"):
        decode_scan(parse_reply(bytes(data[:-2])), request)


def test_pp_transcript_parses_and_gives_the_geometry():
    reply = parse_reply(PP_TRANSCRIPT[:-2])
    pp = parse_info(reply.lines, "PP")
    assert pp["MODL"] == "URG-04LX(Hokuyo Automatic Co.,Ltd.)"
    geometry = DeviceParameters.from_pp(pp, "/dev/ttyACM0")
    assert (geometry.first_step, geometry.front_step, geometry.last_step) == (44, 384, 725)
    assert geometry.steps_per_turn == 1024 and geometry.rpm == 600
    assert geometry.scan_time == pytest.approx(0.1)
    assert geometry.angle(384 + 256) == pytest.approx(np.pi / 2)
    for line in reply.lines:
        key, value = line[:-2].decode().split(":", 1)
        assert info_line(key, value) == line


def test_pp_with_a_missing_key_is_refused_by_name():
    pp = {"MODL": "x", "DMIN": "20", "DMAX": "5600", "ARES": "1024", "AMIN": "44",
          "AMAX": "725", "SCAN": "600"}
    with pytest.raises(Exception, match="AFRT"):
        DeviceParameters.from_pp(pp, "/dev/ttyACM0")


def test_info_line_with_bad_checksum():
    with pytest.raises(ScipChecksumError, match="PP line 1"):
        parse_info([b"DMIN:20;5"], "PP")


def test_md_request_and_echo_with_remaining_count():
    request = ScanRequest("MD", 44, 725, 1, 0, 0)
    assert request.line() == b"MD0044072501000"
    assert request.line(remaining=7) == b"MD0044072501007"
    assert request.echo_prefix == b"MD00440725010"
    assert ScanRequest.parse(b"MD0044072501000;tag") == request
    assert ScanRequest("MD", 44, 725, 3).n_values == 228  # ceil(682 / 3)
    assert ScanRequest("MS", 0, 9).width == 2


def test_scip11_style_status_is_kept():
    reply = parse_reply(b"SCIP2.0\n0")
    assert reply.status == b"0" and not reply.is_scip2


def test_find_reply_after_garbage_and_after_a_cut_reply():
    request = ScanRequest("MD", 44, 725, 1)
    scan = encode_scan(request, b"99", 77, np.full(682, 1234), remaining=0)[:-2]
    assert find_reply(b"#$%garbage\n" + scan, request.echo_prefix) == 11
    cut = scan[:400]  # cut mid-line: runs straight into the next echo
    assert find_reply(cut + scan, request.echo_prefix) == 400
    assert find_reply(b"no echo here\nat all", request.echo_prefix) == -1


def test_framer_splits_at_empty_lines_across_chunks():
    framer = ReplyFramer()
    stream = GD_VECTOR + TM1_VECTOR
    for i in range(0, len(stream), 5):
        framer.feed(stream[i:i + 5])
    assert framer.next_block() == GD_VECTOR[:-2]
    assert framer.next_block() == TM1_VECTOR[:-2]
    assert framer.next_block() is None


def test_framer_bounds_endless_garbage():
    framer = ReplyFramer(limit=1000)
    framer.feed(b"x" * 5000)
    assert framer.discarded == 5000 - 250
    framer.feed(b"\n\n" + TM1_VECTOR)
    assert framer.next_block() == b"x" * 250
    assert framer.next_block() == TM1_VECTOR[:-2]

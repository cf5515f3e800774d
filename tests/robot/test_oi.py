"""The Open Interface tables, encoders and decoders, byte for byte against the spec's examples."""

from __future__ import annotations

import math
import re

import pytest
from hypothesis import given
from hypothesis import strategies as st

from mailbot.messages import BaseSensors, ChargingState, OiMode
from mailbot.robot import oi, packets
from mailbot.robot.oi import Opcode

# ------------------------------------------------------------------ opcodes and command encoders


def test_opcodes_are_the_specs_numbers() -> None:
    assert (Opcode.START, Opcode.SAFE, Opcode.FULL, Opcode.POWER, Opcode.STOP) == (128, 131, 132, 133, 173)
    assert (Opcode.DRIVE, Opcode.DRIVE_DIRECT, Opcode.DRIVE_PWM, Opcode.SEEK_DOCK) == (137, 145, 146, 143)
    assert (Opcode.LEDS, Opcode.SONG, Opcode.PLAY, Opcode.SENSORS) == (139, 140, 141, 142)
    assert (Opcode.STREAM, Opcode.QUERY_LIST, Opcode.PAUSE_RESUME_STREAM, Opcode.RESET) == (148, 149, 150, 7)


def test_drive_direct_sends_the_right_wheel_first() -> None:
    assert oi.drive_direct(500, -500) == bytes([145, 0x01, 0xF4, 0xFE, 0x0C])
    assert oi.drive_direct(0, 100) == bytes([145, 0, 0, 0, 100])


def test_drive_direct_clamps_and_rounds() -> None:
    assert oi.drive_direct(600, -700.4) == oi.drive_direct(500, -500)
    assert oi.drive_direct(199.6, -0.4) == bytes([145, 0, 200, 0, 0])
    with pytest.raises(ValueError, match="left wheel speed nan"):
        oi.drive_direct(0, math.nan)


def test_drive_matches_the_specs_example_and_special_radii() -> None:
    assert oi.drive(-200, 500) == bytes([137, 255, 56, 1, 244])
    assert oi.drive(100, oi.RADIUS_STRAIGHT) == bytes([137, 0, 100, 0x80, 0x00])
    assert oi.drive(100, 0x7FFF) == bytes([137, 0, 100, 0x7F, 0xFF])
    assert oi.drive(100, oi.RADIUS_SPIN_CW) == bytes([137, 0, 100, 0xFF, 0xFF])
    assert oi.drive(100, oi.RADIUS_SPIN_CCW) == bytes([137, 0, 100, 0, 1])
    assert oi.drive(900, -2000)[1:3] == bytes([0x01, 0xF4])
    with pytest.raises(ValueError, match=re.escape("drive radius (mm) 2001 is outside -2000..2000")):
        oi.drive(100, 2001)


def test_drive_pwm_clamps_to_255() -> None:
    assert oi.drive_pwm(300, -255) == bytes([146, 0, 255, 0xFF, 0x01])


def test_sensor_requests() -> None:
    assert oi.stream([29, 13]) == bytes([148, 2, 29, 13])
    assert oi.query_list([7, 13]) == bytes([149, 2, 7, 13])
    assert oi.sensors(100) == bytes([142, 100])
    assert oi.pause_stream() == bytes([150, 0])
    assert oi.resume_stream() == oi.pause_stream(False) == bytes([150, 1])


def test_sensor_requests_refuse_bad_lists() -> None:
    with pytest.raises(ValueError, match="unknown sensor packet id 99"):
        oi.stream([7, 99])
    with pytest.raises(ValueError, match="number of packet ids 0"):
        oi.query_list([])
    with pytest.raises(ValueError, match="sensor packet 7 is asked for twice"):
        oi.stream([0, 7])
    # Group 100 is 84 bytes a frame: fine at 115200 baud, more than 19200 baud carries in 15 ms.
    assert oi.stream_frame_bytes([100]) == 84
    assert oi.stream([100]) == bytes([148, 1, 100])
    with pytest.raises(ValueError, match="84 bytes exceeds the 28 bytes 19200 baud carries"):
        oi.stream([100], baud_rate=19200)
    assert oi.stream_budget() == 172


def test_leds_match_the_specs_example() -> None:
    assert oi.leds(dock=True, power_colour=0, power_intensity=128) == bytes([139, 4, 0, 128])
    assert oi.leds(debris=True, spot=True, check_robot=True, power_colour=255)[1:3] == bytes([11, 255])
    with pytest.raises(ValueError, match=re.escape("power LED intensity 256 is outside 0..255")):
        oi.leds(power_intensity=256)


def test_songs() -> None:
    assert oi.song(0, [(60, 32), (0, 16)]) == bytes([140, 0, 2, 60, 32, 0, 16])
    assert oi.play(3) == bytes([141, 3])
    with pytest.raises(ValueError, match=re.escape("song number 5 is outside 0..4")):
        oi.play(5)
    with pytest.raises(ValueError, match=re.escape("song length (notes) 17 is outside 1..16")):
        oi.song(1, [(60, 8)] * 17)
    with pytest.raises(ValueError, match="duration 300"):
        oi.song(1, [(60, 300)])


def test_mode_commands() -> None:
    assert oi.start() == oi.passive() == bytes([128])
    assert (oi.safe(), oi.full(), oi.stop(), oi.seek_dock()) == (b"\x83", b"\x84", b"\xad", b"\x8f")
    assert [oi.set_mode(m) for m in OiMode] == [b"\xad", b"\x80", b"\x83", b"\x84"]
    assert oi.baud(115200) == bytes([129, 11])
    assert oi.baud(19200) == bytes([129, 7])
    with pytest.raises(ValueError, match="baud rate 1234"):
        oi.baud(1234)


def test_command_length_agrees_with_every_encoder() -> None:
    commands = [
        oi.start(),
        oi.reset(),
        oi.power_down(),
        oi.drive(10, 20),
        oi.drive_direct(1, 2),
        oi.drive_pwm(1, 2),
        oi.leds(),
        oi.song(2, [(60, 8)] * 5),
        oi.play(1),
        oi.sensors(7),
        oi.query_list([7, 13, 101]),
        oi.stream(list(packets.BASE_SENSOR_IDS)),
        oi.pause_stream(),
        oi.baud(57600),
    ]
    for command in commands:
        assert oi.command_length(command) == len(command)
        assert oi.command_length(command[:1]) in (None, len(command))
    assert oi.command_length(b"") is None
    assert oi.command_length(bytes([140, 0])) is None
    with pytest.raises(ValueError, match="unknown opcode 200"):
        oi.command_length(bytes([200]))


# ------------------------------------------------------------------ the packet table

SIGNED = {19, 20, 23, 24, 39, 40, 41, 42, 43, 44, 54, 55, 56, 57}
TWO_BYTES = {
    19,
    20,
    22,
    23,
    25,
    26,
    27,
    28,
    29,
    30,
    31,
    33,
    39,
    40,
    41,
    42,
    43,
    44,
    *range(46, 52),
    54,
    55,
    56,
    57,
}
GROUP_BYTES = {0: 26, 1: 10, 2: 6, 3: 10, 4: 14, 5: 12, 6: 52, 100: 80, 101: 28, 106: 12, 107: 9}


def test_table_covers_packets_7_to_58_with_the_notes_sizes_and_signs() -> None:
    assert sorted(packets.PACKETS) == list(range(7, 59))
    for pid, spec in packets.PACKETS.items():
        assert spec.id == pid
        assert spec.size == (2 if pid in TWO_BYTES else 1), pid
        assert spec.signed == (pid in SIGNED), pid
        kind_low = -(1 << (8 * spec.size - 1)) if spec.signed else 0
        kind_high = (1 << (8 * spec.size - int(spec.signed))) - 1
        assert kind_low <= spec.low < spec.high <= kind_high, pid


def test_group_sizes_are_the_specs() -> None:
    assert {g: spec.size for g, spec in packets.GROUPS.items()} == GROUP_BYTES
    assert {g: packets.packet_size(g) for g in GROUP_BYTES} == GROUP_BYTES
    assert packets.GROUPS[100].members == tuple(range(7, 59))


def test_documented_ranges() -> None:
    p = packets.PACKETS
    assert (p[21].low, p[21].high) == (0, 5)
    assert (p[35].low, p[35].high) == (0, 3)
    assert (p[27].high, p[28].high, p[46].high, p[51].high) == (1023, 4095, 4095, 4095)
    assert (p[41].low, p[41].high) == (-500, 500)
    assert p[43].in_range(-32768) and p[43].in_range(32767)
    assert not p[35].in_range(4)


# ------------------------------------------------------------------ decoders


def test_sixteen_bit_edges() -> None:
    assert packets.decode_packet(43, b"\x7f\xff") == 32767
    assert packets.decode_packet(43, b"\x80\x00") == -32768
    assert packets.decode_packet(44, b"\xff\xff") == -1
    assert packets.decode_packet(22, b"\xff\xff") == 65535
    assert packets.decode_packet(25, b"\x80\x00") == 32768
    assert packets.decode_packet(24, b"\xff") == -1
    assert packets.decode_packet(29, b"\x02\x19") == 537


def test_decode_refuses_wrong_lengths_and_groups() -> None:
    with pytest.raises(ValueError, match="packet 43 \\(left_encoder\\) has 2 data bytes, got 3"):
        packets.decode_packet(43, b"\x00\x00\x00")
    with pytest.raises(ValueError, match="packet 6 is a group"):
        packets.decode_packet(6, bytes(52))
    with pytest.raises(ValueError, match="have 80 data bytes, got 79"):
        packets.decode_packets([100], bytes(79))


def test_decode_packets_splits_a_query_list_reply() -> None:
    values = packets.decode_packets([7, 29, 13], bytes([0b0011, 0x02, 0x19, 1]))
    assert values == {7: 3, 29: 537, 13: 1}
    group = packets.decode_packets([101], bytes(range(28)))
    assert sorted(group) == list(range(43, 59))
    assert group[43] == 0x0001 and group[45] == 4 and group[58] == 27


packet_and_value = st.sampled_from(sorted(packets.PACKETS)).flatmap(
    lambda pid: st.tuples(st.just(pid), st.integers(packets.PACKETS[pid].low, packets.PACKETS[pid].high))
)


@given(packet_and_value)
def test_encode_decode_round_trip(pv: tuple[int, int]) -> None:
    pid, value = pv
    data = packets.encode_packet(pid, value)
    assert len(data) == packets.PACKETS[pid].size
    assert packets.decode_packet(pid, data) == value


@given(st.lists(packet_and_value, min_size=1, max_size=20, unique_by=lambda pv: pv[0]))
def test_encode_decode_round_trip_of_lists(pvs: list[tuple[int, int]]) -> None:
    ids = [pid for pid, _ in pvs]
    values = dict(pvs)
    assert packets.decode_packets(ids, packets.encode_packets(ids, values)) == values


def test_encode_refuses_values_that_do_not_fit() -> None:
    with pytest.raises(ValueError, match="packet 43 \\(left_encoder\\) value 40000 does not fit 2 signed"):
        packets.encode_packet(43, 40000)
    with pytest.raises(ValueError, match="value -1 does not fit 1 unsigned"):
        packets.encode_packet(7, -1)
    assert packets.encode_packet(35, 4) == b"\x04"  # an emulator must be able to send the mode quirk


# ------------------------------------------------------------------ bit fields and codes


def test_bumps_and_wheel_drops_bits() -> None:
    assert packets.BumpsAndWheelDrops.from_byte(0b0001) == packets.BumpsAndWheelDrops(
        True, False, False, False
    )
    assert packets.BumpsAndWheelDrops.from_byte(0b1010) == packets.BumpsAndWheelDrops(
        False, True, False, True
    )
    assert packets.BumpsAndWheelDrops.from_byte(0b0100).wheel_drop_right


def test_light_bumper_bits_run_left_to_right() -> None:
    assert packets.light_bumper_bits(0b000001) == (True, False, False, False, False, False)
    assert packets.light_bumper_bits(0b100100) == (False, False, True, False, False, True)


def test_codes() -> None:
    assert packets.charging_state(3) is ChargingState.TRICKLE_CHARGING
    assert packets.CHARGING_STATE_NAMES[packets.charging_state(5)] == "charging fault"
    assert len(packets.CHARGING_STATE_NAMES) == len(ChargingState)
    with pytest.raises(ValueError, match="charging state 6"):
        packets.charging_state(6)
    assert packets.oi_mode(2) is OiMode.SAFE
    assert packets.oi_mode(4, report_offset=1) is OiMode.FULL
    with pytest.raises(ValueError, match="OI mode 4"):
        packets.oi_mode(4)
    assert packets.on_home_base(2) and packets.on_home_base(3) and not packets.on_home_base(1)


# ------------------------------------------------------------------ base sensors


def _packets(**changes: int) -> dict[int, int]:
    values = {pid: 0 for pid in packets.BASE_SENSOR_IDS}
    values.update({int(k[1:]): v for k, v in changes.items()})
    return values


def test_base_sensors_convert_units_once() -> None:
    values = _packets(
        p7=0b1001,  # bump right, wheel drop left
        p11=1,
        p17=172,
        p21=2,
        p22=15234,
        p23=-1234,
        p25=1500,
        p26=2068,
        p34=2,
        p35=3,
        p43=-5,
        p44=32767,
        p46=1,
        p47=2,
        p48=3,
        p49=4,
        p50=5,
        p51=4095,
    )
    base = packets.base_sensors(values)
    # x / 1000 rounds correctly, so it equals the decimal literal exactly.
    assert base == BaseSensors(
        left_encoder=-5,
        right_encoder=32767,
        bump_left=False,
        bump_right=True,
        wheel_drop_left=True,
        wheel_drop_right=False,
        cliff=True,
        light_bumper=(1, 2, 3, 4, 5, 4095),
        dock_ir=172,
        charging_state=ChargingState.FULL_CHARGING,
        home_base=True,
        battery_charge_ah=1.5,
        battery_capacity_ah=2.068,
        battery_voltage_v=15.234,
        battery_current_a=-1.234,
        mode=OiMode.FULL,
    )
    assert base.battery_fraction == pytest.approx(1500 / 2068)


def test_base_sensors_from_a_group_100_reply() -> None:
    values = packets.decode_packets(
        [100], packets.encode_packets([100], {pid: 0 for pid in range(7, 59)} | {35: 1})
    )
    base = packets.base_sensors(values)
    assert base.mode is OiMode.PASSIVE and not base.cliff and not base.bumped


def test_base_sensors_need_every_packet() -> None:
    values = _packets()
    del values[7], values[44]
    with pytest.raises(ValueError, match="base sensors need packets \\[7, 44\\]"):
        packets.base_sensors(values)


def test_base_sensor_stream_fits_the_link() -> None:
    assert oi.stream_frame_bytes(packets.BASE_SENSOR_IDS) == 57
    assert oi.stream(packets.BASE_SENSOR_IDS)[:2] == bytes([148, len(packets.BASE_SENSOR_IDS)])

"""Calibration files (`mailbot calibrate rssi|ir`): a hand-typed CSV is read, fitted and reported
as JSON, or refused with lines naming the file and line. Never another exception, never a
non-finite number in the report."""

from __future__ import annotations

import json
import math

from hypothesis import given
from hypothesis import strategies as st

from mailbot.calibration import (
    MIN_PATH_LOSS_EXPONENT,
    decode_text,
    fit_path_loss,
    parse_ping_log,
    parse_rssi_csv,
)
from mailbot.errors import MailbotError
from mailbot.ir import PROFILES
from mailbot.ir_calibration import fit_ir, parse_ir_csv
from tests.fuzz.conftest import FUZZ
from tests.fuzz.strategies import NEWLINES, NUMBERS, ODD, SEPARATORS, encoded, token_text

#: Rows and pieces of rows of the calibration files, good and bad.
RSSI_TOKENS = (
    *(f"{d},{r}\n" for d in ("0.5", "1", "2", "4", "8") for r in ("-55", "-70", "-88")),
    "distance_m,rssi\n", *NUMBERS, *ODD, *SEPARATORS, *NEWLINES,
)  # fmt: skip
IR_ROWS = (("0.05", "2.2"), ("0.1", "1.3"), ("0.2", "0.7"), ("0.3", "0.45"))
IR_TOKENS = (
    *(f"{s}{d},{v}\n" for s in ("", "front,", "rear,", "1,") for d, v in IR_ROWS),
    "sensor,distance_m,volts\n", "distance_m,volts\n", "FRONT,", *NUMBERS, *ODD, *SEPARATORS, *NEWLINES,
)  # fmt: skip
PING_TOKENS = (
    "timestamp,address,rssi\n", "2023-03-01T10:00:00", "2023-03-01T10:00:01+02:00", "2023-13-01", "20230301",
    ",aa:bb:cc:dd:ee:ff,", ",AA:BB:CC:DD:EE:01,", ",,", "-70\n", "-200\n", "0\n",
    *NUMBERS, *ODD, *SEPARATORS, *NEWLINES,
)  # fmt: skip


def files(tokens: tuple[str, ...]) -> st.SearchStrategy[bytes]:
    return st.binary(max_size=200) | encoded(token_text(tokens))


#: The file name the parsers are told; every refusal must name it.
SOURCE = "/srv/readings.csv"


def refused_in_lines(error: MailbotError) -> None:
    for line in str(error).splitlines():
        assert line.startswith(f"{SOURCE}:"), line
        assert "Traceback" not in line


def json_is_finite(value: object) -> None:
    text = json.dumps(value, allow_nan=False)  # raises on NaN or infinity
    assert "Infinity" not in text and "NaN" not in text


@FUZZ
@given(files(RSSI_TOKENS))
def test_an_rssi_file_is_a_fit_or_lines_naming_the_file(data: bytes) -> None:
    try:
        distances, rssi = parse_rssi_csv(decode_text(data, SOURCE), SOURCE)
    except MailbotError as error:
        refused_in_lines(error)
        return
    assert distances.size == rssi.size >= 2
    try:
        fit = fit_path_loss(distances, rssi)
    except MailbotError as error:
        assert str(error).startswith("fit: ")
        return
    json_is_finite(fit.as_dict())
    # The command refuses a fit below the minimum exponent; above it the range is a number or null.
    if fit.path_loss_exponent >= MIN_PATH_LOSS_EXPONENT:
        assert (
            fit.as_dict()["range_at_minus_90_dbm_m"] is None or fit.as_dict()["range_at_minus_90_dbm_m"] > 0
        )


@FUZZ
@given(
    files(IR_TOKENS),
    st.sampled_from([None, "front", "rear"]),
)
def test_an_ir_file_is_a_fit_or_lines_naming_the_file(data: bytes, sensor: str | None) -> None:
    try:
        readings = parse_ir_csv(decode_text(data, SOURCE), SOURCE, sensor)
    except MailbotError as error:
        refused_in_lines(error)
        return
    assert readings
    profile = PROFILES["gp2y0a41"]
    for name, r in readings.items():
        source = f"{SOURCE}:{r.last_line}"
        try:
            fit = fit_ir(r.distances_m, r.volts, profile, name, source=source)
        except MailbotError as error:
            assert str(error).startswith(source)
            continue
        assert math.isfinite(fit.a_cm) and fit.a_cm > 0 and fit.b < 0
        assert math.isfinite(fit.residual_rms_cm)


@FUZZ
@given(files(PING_TOKENS))
def test_a_ping_log_is_readings_or_lines_naming_the_file(data: bytes) -> None:
    try:
        times, macs, rssi = parse_ping_log(decode_text(data, SOURCE), SOURCE)
    except MailbotError as error:
        refused_in_lines(error)
        return
    assert times.size == len(macs) == rssi.size
    assert all(math.isfinite(t) for t in times)
    assert all(-127 <= r < 0 for r in rssi)

"""The trace chunk codec: bit-exact round trips, NaN kept, corrupt chunks refused."""

from __future__ import annotations

import struct
import zlib

import numpy as np
import pytest

from loadsim.channels import SIGNALS
from loadsim.storage.chunks import FORMAT_VERSION, HEADER_SIZE, chunk_shape, decode_rows, encode_rows

COLUMNS = len(SIGNALS)


def noisy_rows(n: int = 1000, columns: int = COLUMNS, seed: int = 7) -> np.ndarray:
    """Rows like a record's: smooth signals with sensor noise and quantisation, float32."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * 1e-3
    base = 5000.0 * np.sin(2 * np.pi * (1.0 + 5.0 * t)[:, None] * t[:, None] + np.arange(columns))
    rows = base + rng.normal(0.0, 20.0, size=(n, columns))
    rows[:, 1] = np.round(rows[:, 1] / 4.0) * 4.0  # a quantised (ADC) channel
    rows[:, -1] = 0.0  # an idle set-point
    return rows.astype(np.float32)


def same_bits(a: np.ndarray, b: np.ndarray) -> bool:
    return a.shape == b.shape and a.dtype == b.dtype and np.array_equal(a.view(np.uint32), b.view(np.uint32))


def test_round_trip_is_bit_exact_and_compresses() -> None:
    rows = noisy_rows()
    data = encode_rows(rows)
    back = decode_rows(data)
    assert back.dtype == np.float32 and back.shape == rows.shape
    assert same_bits(back, rows)
    assert back.flags.c_contiguous and back.flags.writeable
    assert len(data) < 0.85 * rows.nbytes  # noisy data still shrinks


def test_special_values_are_kept_bit_for_bit() -> None:
    rows = noisy_rows(64)
    quiet_nan = np.float32("nan")
    payload_nan = np.array([0x7FC12345], dtype=np.uint32).view(np.float32)[0]
    negative_nan = np.array([0xFFC00001], dtype=np.uint32).view(np.float32)[0]
    rows[3, 0] = quiet_nan
    rows[4, 1] = payload_nan
    rows[5, 2] = negative_nan
    rows[6, 3] = np.inf
    rows[7, 4] = -np.inf
    rows[8, 5] = -0.0
    rows[9, 6] = np.finfo(np.float32).tiny / 2  # subnormal
    rows[10, 7] = np.finfo(np.float32).max
    rows[:, 8] = np.nan  # a dead sensor: a whole column of NaN
    back = decode_rows(encode_rows(rows))
    assert same_bits(back, rows)
    assert np.isnan(back[3, 0]) and np.signbit(back[8, 5])


@pytest.mark.parametrize("shape", [(0, COLUMNS), (1, COLUMNS), (1, 1), (5000, 1), (3, 300)])
def test_shapes(shape: tuple[int, int]) -> None:
    rows = np.random.default_rng(1).normal(size=shape).astype(np.float32)
    data = encode_rows(rows)
    assert chunk_shape(data) == shape
    assert same_bits(decode_rows(data), rows)


def test_header_layout() -> None:
    data = encode_rows(noisy_rows(10))
    assert data[:2] == b"LT"
    assert data[2] == FORMAT_VERSION
    assert struct.unpack_from("<HI", data, 3) == (COLUMNS, 10)
    assert HEADER_SIZE == 9


def test_other_dtypes_are_stored_as_float32() -> None:
    rows64 = noisy_rows(20).astype(np.float64) + 1e-9  # below float32 resolution
    assert same_bits(decode_rows(encode_rows(rows64)), rows64.astype(np.float32))
    ints = np.arange(12).reshape(4, 3)
    assert same_bits(decode_rows(encode_rows(ints)), ints.astype(np.float32))
    fortran = np.asfortranarray(noisy_rows(50))
    assert same_bits(decode_rows(encode_rows(fortran)), np.ascontiguousarray(fortran))
    view = noisy_rows(50)[::2, 1:5]  # strided, not contiguous
    assert same_bits(decode_rows(encode_rows(view)), np.ascontiguousarray(view))


def test_both_levels_decode_the_same() -> None:
    rows = noisy_rows()
    fast, small = encode_rows(rows, level=1), encode_rows(rows, level=9)
    assert len(small) <= len(fast)
    assert same_bits(decode_rows(fast), decode_rows(small))


@pytest.mark.parametrize(
    "rows",
    [np.zeros(5, np.float32), np.zeros((2, 3, 4), np.float32), np.zeros((4, 0), np.float32), np.array([["a", "b"]])],
    ids=["1-D", "3-D", "no-columns", "strings"],
)
def test_encode_refuses_what_is_not_rows(rows: np.ndarray) -> None:
    with pytest.raises(ValueError):
        encode_rows(rows)


def _with_header(payload: bytes, columns: int = COLUMNS, rows: int = 10, magic: bytes = b"LT", version: int = 1) -> bytes:
    return struct.pack("<2sBHI", magic, version, columns, rows) + payload


def _corruptions() -> dict[str, bytes]:
    good = encode_rows(noisy_rows(200))
    body = good[HEADER_SIZE:]
    flipped = bytearray(good)
    flipped[len(good) // 2] ^= 0x40
    raw = noisy_rows(10).tobytes()
    return {
        "empty": b"",
        "short header": good[:5],
        "header only": good[:HEADER_SIZE],
        "wrong magic": b"XX" + good[2:],
        "future version": good[:2] + bytes([FORMAT_VERSION + 1]) + good[3:],
        "zero columns": _with_header(zlib.compress(b""), columns=0, rows=0),
        "truncated": good[: len(good) - 7],
        "bit flip": bytes(flipped),
        "trailing bytes": good + b"\x00",
        "rows overstated": _with_header(zlib.compress(raw), rows=11),
        "rows understated": _with_header(zlib.compress(raw), rows=9),
        "columns changed": _with_header(zlib.compress(raw), columns=COLUMNS - 1),
        "not zlib": _with_header(raw),
        "huge header, tiny body": _with_header(body[:40], columns=0xFFFF, rows=0xFFFFFFFF),
    }


@pytest.mark.parametrize("name", list(_corruptions()))
def test_decode_refuses_corrupt_chunks(name: str) -> None:
    with pytest.raises(ValueError):
        decode_rows(_corruptions()[name])


def test_decode_checks_the_expected_column_count() -> None:
    data = encode_rows(noisy_rows(10))
    assert decode_rows(data, columns=COLUMNS).shape == (10, COLUMNS)
    with pytest.raises(ValueError, match="columns"):
        decode_rows(data, columns=COLUMNS + 1)


def test_decode_accepts_buffers() -> None:
    rows = noisy_rows(30)
    data = encode_rows(rows)
    assert same_bits(decode_rows(memoryview(data)), rows)
    assert same_bits(decode_rows(bytearray(data)), rows)

"""The trace chunk codec: consecutive float32 record rows to compressed bytes and back.

A chunk is ``(n, columns)`` float32 rows (the record's :data:`loadsim.channels.SIGNALS`; time
follows from the tick). Its bytes are a 9-byte header and a zlib stream:

=======  =====  ==========================================================
offset   size   field
=======  =====  ==========================================================
0        2      magic ``b"LT"``
2        1      format version, ``1``
3        2      column count, unsigned little-endian
5        4      row count, unsigned little-endian
9        ...    zlib stream (its own Adler-32 checksum)
=======  =====  ==========================================================

Version 1 compresses, instead of the rows as they are, the same bits rearranged so that zlib
finds repetition: each column's float32 bit patterns (little-endian ``uint32``) as differences
from the row before (wrapping, so exactly reversible, NaN payloads included), then grouped by
byte plane (all least significant bytes of column 0, then its next bytes, ..., then column 1).
On noisy predicted records this stores a chunk in about 60 % of its raw size, against 80 % for
zlib of the plain rows; see :data:`ZLIB_LEVEL` for the measurements.

Example
-------
>>> import numpy as np
>>> rows = np.arange(12, dtype=np.float32).reshape(4, 3)
>>> bool((decode_rows(encode_rows(rows)) == rows).all())
True
"""

from __future__ import annotations

import struct
import zlib

import numpy as np

__all__ = ["FORMAT_VERSION", "ZLIB_LEVEL", "HEADER_SIZE", "encode_rows", "decode_rows", "chunk_shape"]

FORMAT_VERSION = 1
#: zlib level 6. Measured on predicted 1 kHz records (``predict`` of the thesis profiles
#: force-tracking-chirp, disturbance-rejection and loading-10kn-1hz on the shipped bench: 11
#: float32 signals with sensor noise and quantisation), 1000-row chunks, one core of the
#: development machine: level 6 stores 1.69-2.17x smaller than raw at ~33 MB/s encoding
#: (1.3 ms a chunk); level 1 1.63-2.06x at 70-95 MB/s (0.6 ms); decoding ~190 MB/s either way
#: (0.23 ms). zlib of the plain rows gives only 1.24-1.29x. A run writes 44 kB/s, so level 6
#: costs ~1.3 ms of CPU per second of run: the smaller store wins.
ZLIB_LEVEL = 6
_MAGIC = b"LT"
_HEADER = struct.Struct("<2sBHI")
HEADER_SIZE = _HEADER.size
_MAX_COLUMNS = 0xFFFF
_MAX_ROWS = 0xFFFFFFFF


def encode_rows(rows: np.ndarray, *, level: int = ZLIB_LEVEL) -> bytes:
    """Compress ``(n, columns)`` rows, stored as float32, into a chunk's bytes.

    Values of another float or integer dtype are converted to float32 first (as the record
    stores them); NaN and infinities are kept bit for bit.

    Raises
    ------
    ValueError
        If ``rows`` is not two-dimensional, has no column, more than 65535 columns or more
        than 2**32 - 1 rows, or is not numeric.
    """
    array = np.asarray(rows)
    if array.ndim != 2:
        raise ValueError(f"trace rows must be a 2-D array (rows, columns), got shape {array.shape}")
    n, columns = array.shape
    if not 1 <= columns <= _MAX_COLUMNS:
        raise ValueError(f"trace rows must have 1 to {_MAX_COLUMNS} columns, got {columns}")
    if n > _MAX_ROWS:
        raise ValueError(f"a trace chunk holds at most {_MAX_ROWS} rows, got {n}")
    if array.dtype.kind not in "fiub":
        raise ValueError(f"trace rows must be numeric, got dtype {array.dtype}")
    bits = np.ascontiguousarray(array, dtype="<f4").view("<u4")
    delta = np.empty_like(bits)
    if n:
        delta[0] = bits[0]
        np.subtract(bits[1:], bits[:-1], out=delta[1:])
    planes = delta.view(np.uint8).reshape(n, columns, 4).transpose(1, 2, 0)
    payload = zlib.compress(np.ascontiguousarray(planes).tobytes(), level)
    return _HEADER.pack(_MAGIC, FORMAT_VERSION, columns, n) + payload


def chunk_shape(data: bytes) -> tuple[int, int]:
    """``(rows, columns)`` of a chunk, read from its header alone.

    Raises
    ------
    ValueError
        If ``data`` does not start with a chunk header of a known version.
    """
    view = memoryview(data)
    if len(view) < HEADER_SIZE:
        raise ValueError(f"not a trace chunk: {len(view)} bytes, shorter than the {HEADER_SIZE}-byte header")
    magic, version, columns, n = _HEADER.unpack_from(view)
    if magic != _MAGIC:
        raise ValueError(f"not a trace chunk: magic {bytes(magic)!r}, expected {_MAGIC!r}")
    if version != FORMAT_VERSION:
        raise ValueError(f"trace chunk format version {version} is not supported (this build reads {FORMAT_VERSION})")
    if columns == 0:
        raise ValueError("corrupt trace chunk: header says 0 columns")
    return n, columns


def decode_rows(data: bytes, *, columns: int | None = None) -> np.ndarray:
    """The ``(n, columns)`` float32 rows of a chunk, exactly as they were encoded.

    ``columns``, if given, is the column count the caller expects; a chunk with another count
    is refused.

    Raises
    ------
    ValueError
        If the bytes are not an intact chunk: wrong magic or version, truncated, checksum or
        length mismatch, trailing bytes, or an unexpected column count.
    """
    n, ncols = chunk_shape(data)
    if columns is not None and ncols != columns:
        raise ValueError(f"trace chunk has {ncols} columns, expected {columns}")
    expected = n * ncols * 4
    inflater = zlib.decompressobj()
    try:
        # max_length bounds the memory a corrupt or hostile header can make us allocate.
        raw = inflater.decompress(memoryview(data)[HEADER_SIZE:], expected + 1)
    except zlib.error as exc:
        raise ValueError(f"corrupt trace chunk: {exc}") from None
    if not inflater.eof:
        if len(raw) > expected:
            raise ValueError(f"corrupt trace chunk: more than the {expected} bytes its header announces")
        raise ValueError("corrupt trace chunk: truncated compressed data")
    if inflater.unused_data or inflater.unconsumed_tail:
        raise ValueError("corrupt trace chunk: trailing bytes after the compressed data")
    if len(raw) != expected:
        raise ValueError(f"corrupt trace chunk: {len(raw)} bytes of data, header announces {expected}")
    planes = np.frombuffer(raw, dtype=np.uint8).reshape(ncols, 4, n)
    delta = np.ascontiguousarray(planes.transpose(2, 0, 1)).view("<u4").reshape(n, ncols)
    bits = np.cumsum(delta, axis=0, dtype="<u4")  # wraps modulo 2**32, undoing the differences
    return bits.view("<f4").astype(np.float32, copy=False)

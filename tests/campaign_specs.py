"""Campaign specifications the campaign tests share, and the check of a Parquet export against the CSV."""

from __future__ import annotations

import csv
import io

import pyarrow.parquet as pq

PROFILE = "thesis/loading-3kn-5hz"


def small_sizing(name: str) -> dict:
    """Two inline valves by two supply pressures against the 3 kN 5 Hz profile: four designs, graded by feasibility."""
    return {
        "name": name,
        "sizing": {
            "valves": [
                {"name": "small", "rated_flow_l_min": 25, "rated_drop_mpa": 3.5, "bandwidth_hz": 80, "price": 1000},
                {"name": "large", "rated_flow_l_min": 40, "rated_drop_mpa": 3.5, "bandwidth_hz": 65, "price": 2000},
            ],
            "grid": {"supply.pressure_mpa": [12, 21]},
            "cost": {"power_price_per_kw": 100},
        },
        "profiles": [PROFILE],
        "criteria": [{"metric": "feasibility_margin", "lower": 0.0}],
    }


def assert_parquet_matches_csv(parquet: bytes, text: str) -> int:
    """The Parquet file holds the CSV's columns and, line by line, its values (null where the CSV is
    empty; integers where it has integers); the number of lines compared."""
    table = pq.read_table(io.BytesIO(parquet))
    lines = list(csv.reader(io.StringIO(text)))
    assert table.column_names == lines[0]
    for name in table.column_names:
        kind = str(table.schema.field(name).type)
        expected = (
            "int64"
            if name in ("index", "seed") or name.startswith("passed:")
            else "string"
            if name in ("design", "verdict", "reason")
            else "double"
        )
        assert kind == expected, (name, kind)
    for line, record in zip(lines[1:], table.to_pylist(), strict=True):
        assert line == ["" if value is None else str(value) for value in record.values()]
    return len(lines) - 1

"""Campaign specifications the campaign tests share."""

from __future__ import annotations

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

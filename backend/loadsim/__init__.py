"""loadsim: operator console for electro-hydraulic load simulators."""

__version__ = "0.1.0"

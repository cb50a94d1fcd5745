"""Limits shared by the profile schema and its virtual-load section (a module of its own, since
the schema imports the section): force, frequency, test-article position."""

__all__ = ["MAX_FORCE_N", "MAX_FREQ_HZ", "MAX_POSITION_MM"]

#: The largest force in N a profile may ask for: its reference, its preload, a virtual load's clamp.
MAX_FORCE_N = 50_000.0
MAX_FREQ_HZ = 200.0
MAX_POSITION_MM = 500.0

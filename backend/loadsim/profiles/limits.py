"""Limits shared by the profile schema and its virtual-load section (a module of its own, since
the schema imports the section)."""

__all__ = ["MAX_FORCE_N"]

#: The largest force in N a profile may ask for: its reference, its preload, a virtual load's clamp.
MAX_FORCE_N = 50_000.0

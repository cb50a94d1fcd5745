"""The real-time worker: paced loop, state machine, interlocks, trace ring, journal."""

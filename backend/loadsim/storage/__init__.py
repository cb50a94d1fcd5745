"""Persistence: SQLAlchemy models, sessions, migrations and the trace chunk codec."""

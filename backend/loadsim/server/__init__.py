"""The console's services, free of HTTP: accounts, runs, plans and their executor, the recorder,
the worker supervisor, the bench and its lease, the profile library, reports, background jobs,
with their lifecycles as tables and domain exceptions that the API maps to status codes in one
place. The API's routers call these and nothing below them (tests/unit/test_layers.py)."""

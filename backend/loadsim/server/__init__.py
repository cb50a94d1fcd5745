"""The console's services, free of HTTP: background jobs (and, as they move here, runs, the plan
executor, the recorder, the worker supervisor and the lease), with their lifecycles as tables and
domain exceptions that the API maps to status codes in one place."""

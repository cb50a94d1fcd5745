"""The REST and WebSocket API: FastAPI app, routers, auth, streaming, and the recorder."""

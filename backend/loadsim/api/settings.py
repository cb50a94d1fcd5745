"""The server's settings, from arguments and ``LOADSIM_*`` environment variables."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

__all__ = ["Settings"]


@dataclass(frozen=True)
class Settings:
    """Everything ``loadsim serve`` needs to know; paths are resolved against ``data_dir``."""

    data_dir: Path
    database_url: str
    bench_path: Path | None = None
    io: str = "sim"
    host: str = "127.0.0.1"
    port: int = 8000
    realtime: bool = True
    lease_s: float = 30.0
    session_hours: float = 12.0
    login_failures: int = 5  # per username and address, in ...
    login_window_s: float = 60.0  # ... this window, before logins are refused for a while
    heartbeat_s: float = 0.2
    frame_hz: float = 25.0
    secure_cookies: bool = False  # set when served over HTTPS

    @property
    def journal_dir(self) -> Path:
        return self.data_dir / "journals"

    @property
    def worker_socket(self) -> Path:
        return self.data_dir / "worker.sock"

    @classmethod
    def from_environment(cls, **given) -> Settings:
        """``given`` values win; then ``LOADSIM_*`` variables; then the embedded defaults."""
        from loadsim.storage.db import database_url

        data_dir = Path(given.pop("data_dir", None) or os.environ.get("LOADSIM_DATA_DIR", "data")).resolve()
        data_dir.mkdir(parents=True, exist_ok=True)
        url = database_url(given.pop("database_url", None), data_dir)
        bench = given.pop("bench_path", None) or os.environ.get("LOADSIM_BENCH")
        return cls(
            data_dir=data_dir,
            database_url=url,
            bench_path=Path(bench) if bench else None,
            **{k: v for k, v in given.items() if v is not None},
        )

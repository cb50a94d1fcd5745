"""A record: every channel of a run at the control period, with CSV and NPZ files."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from loadsim.channels import CHANNELS, SIGNALS, column
from loadsim.errors import ConfigError

__all__ = ["Record", "read_record"]


@dataclass(frozen=True, eq=False)
class Record:
    """Samples of every signal, float32, one row per tick from ``first_tick``.

    Time is not stored: ``time_s = (first_tick + row) * period_s`` keeps full precision in
    an hour-long record whose channels are float32.
    """

    period_s: float
    samples: np.ndarray  # (rows, len(SIGNALS)) float32
    first_tick: int = 0
    meta: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return self.samples.shape[0]

    @property
    def time_s(self) -> np.ndarray:
        return (self.first_tick + np.arange(len(self), dtype=np.float64)) * self.period_s

    @property
    def duration_s(self) -> float:
        return len(self) * self.period_s

    def channel(self, name: str) -> np.ndarray:
        """One channel as float64 (``time_s`` included)."""
        if name == "time_s":
            return self.time_s
        if name not in SIGNALS:
            raise ConfigError(f"unknown channel {name!r}; channels are {', '.join(CHANNELS)}")
        return self.samples[:, column(name)].astype(np.float64)

    def write(self, path: str | Path) -> None:
        """Write ``.csv`` (header row = channel names) or ``.npz`` (one array per channel)."""
        path = Path(path)
        if path.suffix == ".npz":
            arrays = {name: self.samples[:, i] for i, name in enumerate(SIGNALS)}
            np.savez(path, time_s=self.time_s, period_s=np.float64(self.period_s), **arrays)
        elif path.suffix == ".csv":
            table = np.column_stack([self.time_s, self.samples.astype(np.float64)])
            fmt = ["%.6f"] + ["%.7g"] * len(SIGNALS)
            np.savetxt(path, table, delimiter=",", header=",".join(CHANNELS), comments="", fmt=fmt)
        else:
            raise ConfigError(f"{path.name}: a record file ends in .csv or .npz")


def _from_columns(name: str, columns: dict[str, np.ndarray]) -> Record:
    if "time_s" not in columns:
        raise ConfigError(f"{name}: no time_s channel")
    time_s = np.asarray(columns["time_s"], dtype=np.float64)
    if time_s.size < 2 or not np.all(np.isfinite(time_s)):
        raise ConfigError(f"{name}: time_s needs at least two finite samples")
    steps = np.diff(time_s)
    period_s = float(np.median(steps))
    if period_s <= 0 or np.max(np.abs(steps - period_s)) > 0.01 * period_s:
        raise ConfigError(f"{name}: time_s is not evenly sampled")
    unknown = set(columns) - set(CHANNELS)
    if unknown:
        raise ConfigError(f"{name}: unknown channels {', '.join(sorted(unknown))}")
    samples = np.full((time_s.size, len(SIGNALS)), np.nan, dtype=np.float32)
    for i, signal in enumerate(SIGNALS):
        if signal in columns:
            samples[:, i] = columns[signal]
    return Record(period_s, samples, first_tick=int(round(time_s[0] / period_s)))


def read_record(path: str | Path) -> Record:
    """Read a ``.csv`` or ``.npz`` record; channels it lacks read as NaN."""
    path = Path(path)
    try:
        if path.suffix == ".npz":
            with np.load(path) as data:
                columns = {key: data[key] for key in data.files if key != "period_s"}
        elif path.suffix == ".csv":
            with path.open(encoding="utf-8") as handle:
                header = [name.strip() for name in handle.readline().split(",")]
                table = np.loadtxt(handle, delimiter=",", ndmin=2)
            if table.shape[1] != len(header):
                raise ConfigError(f"{path.name}: {len(header)} names in the header, {table.shape[1]} columns")
            columns = dict(zip(header, table.T))
        else:
            raise ConfigError(f"{path.name}: a record file ends in .csv or .npz")
    except ConfigError:
        raise
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read the record ({exc.strerror or exc})") from None
    except ValueError as exc:
        raise ConfigError(f"{path.name}: not a record ({exc})") from None
    return _from_columns(path.name, columns)

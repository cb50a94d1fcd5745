"""The drive repository: drives learnt by drive iteration, their history as it grows, their samples as one chunk."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from sqlalchemy import select
from sqlalchemy.orm import Session

from loadsim.storage.chunks import decode_rows, encode_rows
from loadsim.storage.models import LIVE_DRIVE_STATES, DriveRow

__all__ = ["DRIVE_COLUMNS", "DriveSamples", "add_iteration", "list_drives", "live_drives", "read_samples", "write_samples"]

#: The columns of a drive's stored samples, in order.
DRIVE_COLUMNS = ("target_n", "drive_n", "force_n")


@dataclass(frozen=True)
class DriveSamples:
    """A drive's samples at its period: the target (the profile's reference), the drive, and the force of the last kept repeat."""

    period_s: float
    target_n: np.ndarray
    drive_n: np.ndarray
    force_n: np.ndarray

    @property
    def time_s(self) -> np.ndarray:
        return np.arange(self.target_n.size) * self.period_s


def write_samples(row: DriveRow, target_n: np.ndarray, drive_n: np.ndarray, force_n: np.ndarray) -> None:
    """Store the three series (float32, as a run's samples are) in the row; committed with the caller's transaction."""
    row.samples = encode_rows(np.column_stack([target_n, drive_n, force_n]))


def read_samples(row: DriveRow) -> DriveSamples | None:
    """The row's samples, or None before a repeat was kept."""
    if row.samples is None:
        return None
    rows = decode_rows(row.samples, columns=len(DRIVE_COLUMNS)).astype(np.float64)
    return DriveSamples(row.period_s, rows[:, 0].copy(), rows[:, 1].copy(), rows[:, 2].copy())


def add_iteration(row: DriveRow, iteration: dict) -> None:
    """Append one repeat to the row's history (a new list, so that the JSON column is written)."""
    row.history = [*row.history, iteration]


def list_drives(session: Session, limit: int, offset: int = 0, profile_id: int | None = None) -> list[DriveRow]:
    """Drives, newest first; only those of ``profile_id`` if given."""
    query = select(DriveRow).order_by(DriveRow.created_at.desc(), DriveRow.id.desc())
    if profile_id is not None:
        query = query.where(DriveRow.profile_id == profile_id)
    return list(session.scalars(query.offset(offset).limit(limit)))


def live_drives(session: Session) -> list[DriveRow]:
    """Drives queued or running, oldest first."""
    return list(session.scalars(select(DriveRow).where(DriveRow.state.in_(LIVE_DRIVE_STATES)).order_by(DriveRow.id)))

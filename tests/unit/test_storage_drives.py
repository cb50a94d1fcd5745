"""The drive repository on a migrated database: a drive's samples round-trip through the chunk codec
as float32, its history grows repeat by repeat, drives list newest first (by profile), and live ones
are interrupted at start-up with their history kept."""

from __future__ import annotations

import numpy as np
import pytest

from loadsim.server.drives import interrupt_orphans, plot_samples
from loadsim.server.lifecycles import DRIVES
from loadsim.storage.db import session_factory
from loadsim.storage.drives import add_iteration, list_drives, live_drives, read_samples, write_samples
from loadsim.storage.models import Bench, BenchConfigVersion, DriveRow, Profile, ProfileVersion


def _profile(session, name: str) -> Profile:
    profile = Profile(name=name, latest_version=1)
    session.add(profile)
    session.flush()
    session.add(ProfileVersion(profile_id=profile.id, version=1, body={"name": name}))
    return profile


def _drive(session, profile: Profile, config: BenchConfigVersion, state: str = "running") -> DriveRow:
    row = DriveRow(
        profile_id=profile.id, profile_version=1, profile_name=profile.name, bench_config_version_id=config.id, controller={"kp": 1.0},
        method="drive", model_only=True, max_iterations=5, state=state, history=[], period_s=0.001,
    )  # fmt: skip
    session.add(row)
    session.flush()
    return row


@pytest.fixture
def stored(migrated_engine):
    sessions = session_factory(migrated_engine)
    with sessions.begin() as session:
        bench = Bench(name="b")
        session.add(bench)
        session.flush()
        config = BenchConfigVersion(bench_id=bench.id, version=1, config={})
        session.add(config)
        first, second = _profile(session, "first"), _profile(session, "second")
        session.flush()
        ids = [_drive(session, first, config).id, _drive(session, second, config, "done").id, _drive(session, first, config, "queued").id]
    return sessions, ids, (first.id, second.id)


def test_samples_and_history_round_trip(stored):
    sessions, (drive_id, *_), _ = stored
    rng = np.random.default_rng(3)
    target = 1000 * np.sin(np.linspace(0, 20, 5001))
    drive = target * 1.1 + rng.normal(0, 5, target.size)
    force = target + rng.normal(0, 30, target.size)
    with sessions.begin() as session:
        row = session.get(DriveRow, drive_id)
        assert read_samples(row) is None  # nothing kept yet
        add_iteration(row, {"index": 0, "rms_error_n": 100.0, "frf": None})
    with sessions.begin() as session:
        row = session.get(DriveRow, drive_id)
        add_iteration(row, {"index": 1, "rms_error_n": 5.0, "frf": {"freq_hz": [1.0], "magnitude": [0.9]}})
        write_samples(row, target, drive, force)
    with sessions() as session:
        row = session.get(DriveRow, drive_id)
        assert [h["index"] for h in row.history] == [0, 1] and row.history[1]["frf"]["magnitude"] == [0.9]
        back = read_samples(row)
        assert len(row.samples) < 0.8 * 3 * 4 * target.size  # compressed below its float32 size
    for stored_series, series in ((back.target_n, target), (back.drive_n, drive), (back.force_n, force)):
        np.testing.assert_array_equal(stored_series, series.astype(np.float32))
    assert back.time_s[-1] == pytest.approx(5.0)
    shown = plot_samples(back, 600)
    assert len(shown["time_s"]) <= 600
    for name, series in (("target_n", target), ("drive_n", drive), ("force_n", force)):  # each series keeps its extremes
        assert max(shown[name]) == pytest.approx(series.max(), rel=1e-6) and min(shown[name]) == pytest.approx(series.min(), rel=1e-6)


def test_drives_list_newest_first_and_live_ones_are_interrupted(stored):
    sessions, (running, done, queued), (first, second) = stored
    assert first != second
    with sessions() as session:
        assert [r.id for r in list_drives(session, 10)] == [queued, done, running]
        assert [r.id for r in list_drives(session, 10, profile_id=first)] == [queued, running]
        assert [r.id for r in list_drives(session, 1, offset=1)] == [done]
        assert [r.id for r in live_drives(session)] == [running, queued]
    assert interrupt_orphans(sessions) == [running, queued]
    with sessions() as session:
        assert {session.get(DriveRow, i).state for i in (running, queued)} == {"interrupted"}
        assert session.get(DriveRow, done).state == "done" and live_drives(session) == []


def test_the_drive_lifecycle_is_a_table():
    assert DRIVES.next("queued", "start") == "running" and DRIVES.next("running", "cancel") == "cancelled"
    with pytest.raises(ValueError, match="drive: cannot start while done"):
        DRIVES.next("done", "start")

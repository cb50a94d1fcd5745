"""The console's Dask cluster: started by the first job, reused by the next, its workers at nice 19,
closed after its idle timeout and at the server's stop with no process left behind; a worker
that dies is replaced."""

from __future__ import annotations

import os
import signal
import threading
import time

import pytest

from loadsim.server.dask_cluster import CLUSTER_NICE, ConsoleCluster
from loadsim.server.settings import Settings
from tests.api.live import wait_until


def _settings(idle_s: float) -> Settings:
    return Settings.model_construct(dask_scheduler=None, campaign_workers=1, campaign_cluster_idle_s=idle_s)


def _task_nice() -> tuple[int, int]:
    """In a Dask task: the process id and the nice value of the thread running tasks."""
    return os.getpid(), os.getpriority(os.PRIO_PROCESS, threading.get_native_id())


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:
        with open(f"/proc/{pid}/stat", "rb") as stat:
            return stat.read().rsplit(b")", 1)[1].split()[0] not in (b"Z", b"X")
    except OSError:
        return False


def test_the_first_job_starts_it_the_next_reuses_it_and_it_closes_once_idle():
    console = ConsoleCluster(_settings(idle_s=3.0))
    try:
        assert console.status()["running"] is False
        with console.use() as first:
            assert not first.reused and first.start_s > 0
            address = first.cluster.address
            pid, nice = first.cluster.client.submit(_task_nice, pure=False).result(timeout=60)
            assert nice == CLUSTER_NICE  # the worker's task thread is at the lowest priority
            status = console.status()
            assert status["running"] and status["in_use"] == 1 and status["scheduler"] == first.cluster.address
        with console.use() as second:
            assert second.reused and second.start_s == 0 and second.cluster.address == address
            assert second.cluster.client.submit(_task_nice, pure=False).result(timeout=60)[0] == pid
        status = console.status()
        assert status["jobs_served"] == 2 and status["in_use"] == 0 and status["idle_s"] is not None
        wait_until(lambda: not console.status()["running"], 30, what="the idle cluster to close")
        wait_until(lambda: not _alive(pid), 30, what="its worker process to end")
        with console.use() as third:  # a later job starts a new one
            assert not third.reused and third.cluster.address != address
            pid = third.cluster.client.submit(_task_nice, pure=False).result(timeout=60)[0]
    finally:
        console.close()
    assert not console.status()["running"]
    wait_until(lambda: not _alive(pid), 30, what="no worker process left after close")
    with pytest.raises(RuntimeError, match="stopping"), console.use():
        pass


def test_a_job_in_use_keeps_it_open_past_the_idle_timeout_and_a_dead_worker_is_replaced():
    console = ConsoleCluster(_settings(idle_s=1.0))
    try:
        with console.use() as used:
            client = used.cluster.client
            pid = client.submit(_task_nice, pure=False).result(timeout=60)[0]
            os.kill(pid, signal.SIGKILL)
            time.sleep(1.5)  # past the idle timeout, but in use
            client.wait_for_workers(1, timeout=60)
            replaced, nice = wait_until(lambda: _fresh(client, pid), 60, what="a new worker in the dead one's place")
            assert replaced != pid and nice == CLUSTER_NICE
            assert console.status()["running"]
    finally:
        console.close()


def _fresh(client, dead: int):
    try:
        found = client.submit(_task_nice, pure=False).result(timeout=10)
    except Exception:  # the task went to the dying worker
        return None
    return found if found[0] != dead else None

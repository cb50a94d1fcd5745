"""Live traces over WebSocket: one batched, min/max-decimated frame per display tick.

Frame (JSON, ``type: "frame"``): ``seq``; ``bench`` (state, valve, trip, run, controller, lease);
``timing``; ``execution`` (null, or the plan execution going on: ``id``, ``plan_name``,
``state``, ``current``, ``total``, ``step_name``, ``repeat_index``, ``message``);
``period_s``; ``first_tick`` and ``last_tick`` of the rows the frame covers (the worker's
ticks, idle or not: time = tick * period_s; a run's row k is tick ``bench.run.first_tick + k``,
and a frame may hold rows from before or after the run; ``bench.run.virtual_load`` names the run's
virtual-load model, null without one); ``buckets`` (how many time buckets); ``channels``: for every
subscribed channel ``{"min": [...], "max": [...]}`` per bucket; ``lost``: rows the hub
missed since the last frame. A client subscribes by sending ``{"channels": ["force_n", ...],
"buckets": 20}``; the channels are the record's signals and ``force_error_n``. A slow client
skips frames (it always gets the newest); one that stops reading for 10 s is dropped.
Nothing here waits on a client, and nothing waits on the loop: the hub only reads the ring.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import time

import numpy as np
import orjson
from fastapi import APIRouter, WebSocket, WebSocketDisconnect

from loadsim.api.deps import authenticate, bearer_token, token_from
from loadsim.api.gate import origin_allowed
from loadsim.channels import SIGNALS, column
from loadsim.runtime.ring import TraceRing

__all__ = ["FrameHub", "router", "DEFAULT_CHANNELS", "STREAM_CHANNELS"]

router = APIRouter(tags=["stream"])
DEFAULT_CHANNELS = (
    "force_ref_n",
    "force_n",
    "command_v",
    "spool_v",
    "test_position_mm",
    "test_velocity_est_mm_s",
    "pressure_a_mpa",
    "pressure_b_mpa",
)
DROP_AFTER_S = 10.0
#: The worker status fields every frame carries.
_FRAME_BENCH = {"state", "valve_enabled", "trip", "run", "controller"}
#: The force error (reference - force, N), computed at the full rate before bucketing.
FORCE_ERROR = "force_error_n"
#: What a client may subscribe to: the record's signals and the force error.
STREAM_CHANNELS = (*SIGNALS, FORCE_ERROR)


class _Client:
    def __init__(self, websocket: WebSocket):
        self.websocket = websocket
        self.channels = list(DEFAULT_CHANNELS)
        self.buckets = 20
        self.queue: asyncio.Queue = asyncio.Queue(maxsize=1)
        self.last_sent = time.monotonic()

    def offer(self, frame: str) -> None:
        """Keep only the newest frame for a client that is behind."""
        if self.queue.full():
            with contextlib.suppress(asyncio.QueueEmpty):
                self.queue.get_nowait()
        self.queue.put_nowait(frame)


def _starts(rows: int, count: int) -> np.ndarray:
    """First rows of ``count`` (or fewer, never empty) buckets of consecutive rows."""
    edges = np.unique(np.linspace(0, rows, min(count, rows) + 1).astype(np.int64))
    return edges[:-1]


def _series(rows: np.ndarray, name: str) -> np.ndarray:
    """One streamed channel over the rows: a record signal, or the force error."""
    if name == FORCE_ERROR:
        return rows[:, column("force_ref_n")] - rows[:, column("force_n")]
    return rows[:, column(name)]


class FrameHub:
    """Reads the ring at the frame rate and fans one frame out to every client."""

    def __init__(self, state):
        self.state = state
        self.clients: set[_Client] = set()
        self.ring = TraceRing.attach(state.worker.ring_name)
        self.ring_generation = state.worker.generation
        self.cursor = self.ring.written
        self.seq = 0

    @staticmethod
    def frame(names: tuple[str, ...], buckets: int, ticks: np.ndarray, rows: np.ndarray, lost: int, header: dict) -> str:
        """One frame for a subscription: min and max of each bucket of each channel (NaN as null)."""
        starts = _starts(len(rows), buckets)
        channels = {}
        for name in names:
            series = _series(rows, name)
            low, high = (np.minimum.reduceat(series, starts), np.maximum.reduceat(series, starts)) if len(starts) else ([], [])
            channels[name] = {"min": low, "max": high}
        body = dict(header, buckets=len(starts), channels=channels, lost=lost)
        body["first_tick"] = int(ticks[0]) if len(ticks) else None
        body["last_tick"] = int(ticks[-1]) if len(ticks) else None
        return orjson.dumps(body, option=orjson.OPT_SERIALIZE_NUMPY).decode()

    def _attach_new_ring(self) -> None:
        """A new worker writes a new ring: read that one from now on."""
        generation = self.state.worker.generation
        ring = TraceRing.attach(self.state.worker.ring_name)
        self.ring.close()
        self.ring, self.cursor, self.ring_generation = ring, ring.written, generation

    async def run(self) -> None:
        period = 1.0 / self.state.settings.frame_hz
        loop = asyncio.get_running_loop()
        due = loop.time()
        while True:
            # To a fixed schedule, so the frame rate does not drift by the work of each frame;
            # after a stall the schedule restarts from now instead of sending a burst.
            due = max(due + period, loop.time())
            await asyncio.sleep(due - loop.time())
            if self.state.worker.generation != self.ring_generation:
                try:
                    self._attach_new_ring()
                except (OSError, ValueError):
                    continue  # not there yet: the next tick tries again
            ticks, rows, self.cursor, lost = self.ring.read_since(self.cursor)
            if not self.clients:
                continue
            self.seq += 1
            status = self.state.worker.status
            header = {
                "type": "frame",
                "seq": self.seq,
                "period_s": self.state.bench.controller.period_s,
                "bench": status.model_dump(mode="json", include=_FRAME_BENCH) | {"lease": self.state.lease.describe()},
                "timing": None if status.timing is None else status.timing.model_dump(mode="json"),
                "execution": self.state.executor.describe(),
                "jobs": self.state.jobs.live(),
            }
            now = time.monotonic()
            frames: dict[tuple, str] = {}  # one encoding per subscription, however many viewers share it
            for client in list(self.clients):
                if now - client.last_sent > DROP_AFTER_S:
                    self.clients.discard(client)
                    with contextlib.suppress(Exception):
                        await client.websocket.close(code=1008, reason="too slow")
                    continue
                key = (tuple(client.channels), client.buckets)
                if key not in frames:
                    frames[key] = self.frame(*key, ticks, rows, lost, header)
                client.offer(frames[key])


def _ws_user(websocket: WebSocket, state):
    with state.sessions() as session:
        return authenticate(session, token_from(websocket))


@router.websocket("/stream")
async def stream(websocket: WebSocket):
    state = websocket.app.state.loadsim
    hub: FrameHub = websocket.app.state.hub
    by_cookie = bearer_token(websocket) is None
    if by_cookie and not origin_allowed(websocket, state.settings.cors_origins):  # a page of another site, with our cookie
        await websocket.close(code=1008, reason="cross-site connection refused")
        return
    if await asyncio.to_thread(_ws_user, websocket, state) is None:
        await websocket.close(code=1008, reason="not authenticated")
        return
    await websocket.accept()
    client = _Client(websocket)
    hub.clients.add(client)

    async def receive():
        while True:
            text = await websocket.receive_text()
            try:
                message = json.loads(text)
                names = [n for n in message.get("channels", client.channels) if n in STREAM_CHANNELS]
                buckets = int(min(max(int(message.get("buckets", client.buckets)), 1), 200))
            except (ValueError, TypeError, AttributeError):
                continue  # a malformed subscription changes nothing
            client.channels = names or client.channels
            client.buckets = buckets

    receiver = asyncio.create_task(receive())
    try:
        while True:
            frame = await client.queue.get()
            await websocket.send_text(frame)
            client.last_sent = time.monotonic()
    except (WebSocketDisconnect, RuntimeError):
        pass
    finally:
        receiver.cancel()
        hub.clients.discard(client)

"""The live feed: what the pages see while the twin (or the cell) runs, without ever slowing the tick loop.

:class:`LiveFeed` is a runner observer. Each tick it does constant, cheap work (remember the joints); at most
``rate_hz`` times a wall-clock second it builds one ``tick`` message (sim time, current step, TCP speed
against its cap, joint speeds against theirs, gripper width and load, new events); whenever a node's status
changed it sends the ``tree``; when perception took a frame it hands the frame to an image worker thread that
outlines the detected tags and encodes a JPEG off the tick loop. The world model goes out after each look.

:class:`Hub` fans messages out to every open page: each page has its own bounded queue on the web server's
event loop, and a page that falls behind loses its oldest messages; the tick loop only ever appends. A page
that connects mid-run first gets the catch-up (the state, the tree, recent plot points, the events, the world,
the last image).
"""

from __future__ import annotations

import asyncio
import base64
import collections
import contextlib
import logging
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from arrc_bt.serve.trees import from_behaviour

Message = dict[str, Any]
log = logging.getLogger(__name__)
HISTORY = 1200                    # tick messages kept for a page that connects mid-run (a minute at 20 Hz)
QUEUE = 512                       # messages a page may fall behind by before its oldest are dropped


class Hub:
    """Thread-safe fan-out of messages to the pages' websockets, plus the catch-up for new pages."""

    def __init__(self, redact: Callable[[Any], str]):
        self.redact = redact
        self._lock = threading.Lock()
        self._loop: asyncio.AbstractEventLoop | None = None
        self._queues: set[asyncio.Queue[str]] = set()
        self.sent = 0
        self.reset()

    def reset(self) -> None:
        """Forget the last run's catch-up (a new run starts)."""
        with self._lock:
            self._latest: dict[str, Message] = {}
            self._ticks: collections.deque[Message] = collections.deque(maxlen=HISTORY)
            self._events: list[dict[str, Any]] = []
            self._log: collections.deque[str] = collections.deque(maxlen=400)

    def bind(self, loop: asyncio.AbstractEventLoop) -> None:
        self._loop = loop

    def publish(self, msg: Message) -> None:
        """Keep ``msg`` for the catch-up and send it to every page; callable from any thread, never blocks."""
        kind = msg["type"]
        with self._lock:
            if kind == "tick":
                self._ticks.append(msg)
                self._events += msg.get("events", [])
            elif kind == "log":
                self._log.append(msg["line"])
            else:
                self._latest[kind] = msg
        loop = self._loop
        if loop is not None and self._queues and not loop.is_closed():
            text = self.redact(msg)
            with contextlib.suppress(RuntimeError):      # the loop closed meanwhile (the server stops)
                loop.call_soon_threadsafe(self._fanout, text)

    def catch_up(self) -> list[str]:
        """What a page that just connected is sent first, oldest first."""
        with self._lock:
            msgs: list[Message] = [m for k, m in self._latest.items() if k != "state"]
            history = {"type": "history", "ticks": list(self._ticks), "events": list(self._events),
                       "log": list(self._log)}
            state = self._latest.get("state")
        return [self.redact(m) for m in ([state] if state else []) + [history, *msgs]]

    def _fanout(self, text: str) -> None:
        for q in list(self._queues):
            if q.full():
                q.get_nowait()            # this page is behind: drop its oldest message, never wait
            q.put_nowait(text)
            self.sent += 1

    def attach(self) -> asyncio.Queue[str]:
        q: asyncio.Queue[str] = asyncio.Queue(maxsize=QUEUE)
        self._queues.add(q)
        return q

    def detach(self, q: asyncio.Queue[str]) -> None:
        self._queues.discard(q)

    @property
    def pages(self) -> int:
        return len(self._queues)


class FrameTap:
    """The cell's camera port, passed through, keeping the last frame for the page (the executor is unchanged)."""

    def __init__(self, camera: Any):
        self.inner = camera
        self.last: Any = None
        self.count = 0

    def capture(self) -> Any:
        frame = self.inner.capture()
        self.last, self.count = frame, self.count + 1
        return frame


class ImageWorker:
    """Outlines the detected tags and encodes the latest frame as JPEG on its own thread (latest frame wins)."""

    def __init__(self, perception: Any, publish: Callable[[Message], None]):
        self.perception, self.publish = perception, publish
        self._slot: Any = None
        self._wake = threading.Event()
        self._done = False
        self._thread = threading.Thread(target=self._loop, name="arrc-serve-image", daemon=True)
        self._thread.start()

    def offer(self, frame: Any, tick: int) -> None:
        self._slot = (frame, tick)
        self._wake.set()

    def close(self) -> None:
        self._done = True
        self._wake.set()
        self._thread.join(timeout=2.0)

    def _loop(self) -> None:
        while True:
            self._wake.wait()
            self._wake.clear()
            item, self._slot = self._slot, None
            if item is not None:
                try:
                    self.publish(image_message(item[0], item[1], self.perception))
                except Exception:                 # a frame the page cannot get must not end the feed
                    log.exception("live feed: the camera image could not be prepared")
            if self._done:
                return


def image_message(frame: Any, tick: int, perception: Any) -> Message:
    """The frame as a JPEG with the corners of every tag perception decodes in it."""
    import cv2

    tags = []
    for d in perception.detect(frame):
        label = getattr(perception.tags.get(d.tag_id), "label", None)
        tags.append({"id": d.tag_id, "label": label, "corners": np.round(d.corners_px, 1).tolist()})
    ok, jpeg = cv2.imencode(".jpg", cv2.cvtColor(np.asarray(frame.color), cv2.COLOR_RGB2BGR),
                            [cv2.IMWRITE_JPEG_QUALITY, 80])
    h, w = np.asarray(frame.color).shape[:2]
    return {"type": "image", "tick": tick, "t": round(float(frame.stamp), 3), "width": int(w), "height": int(h),
            "jpeg": base64.b64encode(jpeg.tobytes()).decode("ascii") if ok else "", "tags": tags}


class LiveFeed:
    """The runner observer of one run (see the module docstring).

    Args:
        hub: where messages go.
        session: the run's open :class:`arrc_bt.pipeline.Session` (cell, context, config).
        rate_hz: the most ``tick`` messages per wall-clock second.
        image_rate_hz: the most images per wall-clock second (frames come at the perception rate, at most).
    """

    def __init__(self, hub: Hub, session: Any, rate_hz: float = 20.0, image_rate_hz: float = 5.0):
        self.hub, self.session = hub, session
        self.min_gap, self.min_image_gap = 1.0 / rate_hz, 1.0 / image_rate_hz
        limits = session.config.robot.limits
        self.caps = {"tcp_mm_s": limits.max_tcp_speed_mm_s, "joint_deg_s": limits.max_joint_speed_deg_s}
        self.tap = FrameTap(session.cell.camera)
        session.cell.camera = self.tap
        self.images = ImageWorker(session.executor.perception, hub.publish)
        self._q_prev: np.ndarray | None = None
        self._t_prev = 0.0
        self._joint_speeds = np.zeros(6)
        self._last_send = -1e9
        self._last_image = -1e9
        self._frames_sent = 0
        self._snapshots = -1
        self._events = 0
        self._world_at = -1e9
        self.messages = 0
        self._unsent: Message | None = None
        self._runner: Any = None
        session.context.events.subscribe(self._on_event)

    def __call__(self, runner: Any) -> None:
        now = self.session.cell.clock.now()
        q = np.asarray(self.session.cell.arm.joint_positions(), dtype=float)
        if self._q_prev is not None and now > self._t_prev:
            self._joint_speeds = np.degrees(np.abs(q - self._q_prev)) / (now - self._t_prev)
        self._q_prev, self._t_prev = q, now
        self._runner = runner
        if len(runner.snapshots) != self._snapshots:
            self._snapshots = len(runner.snapshots)
            self.publish_tree()
        wall = time.perf_counter()
        message = self._tick_message(runner, now)
        self._unsent = message
        if wall - self._last_send >= self.min_gap:
            self._last_send = wall
            self._send_tick(message)
            if wall - self._world_at >= 1.0:        # staleness grows between looks
                self._world_at = wall
                world = self.session.context.world
                self.hub.publish({"type": "world", "t": round(now, 3),
                                  "rows": world.summary(now) if world is not None else []})
        if self.tap.count != self._frames_sent and wall - self._last_image >= self.min_image_gap:
            self._frames_sent, self._last_image = self.tap.count, wall
            self.images.offer(self.tap.last, runner.tick_count)

    def publish_tree(self) -> None:
        """The tree as it stands now (also mid-tick: while a confirmation holds the tick, the page sees where)."""
        runner = self._runner
        if runner is not None:
            self.hub.publish({"type": "tree", "tick": runner.tick_count, "t": round(self.session.cell.clock.now(), 3),
                              "tree": from_behaviour(runner.task.root)})

    def _tick_message(self, runner: Any, now: float) -> Message:
        trace = self.session.tcp_trace
        period = self.session.period
        tcp_speed = float(np.linalg.norm(trace[-1][1] - trace[-2][1]) / period) if len(trace) > 1 else 0.0
        tcp = trace[-1][1] if trace else np.zeros(3)
        g = self.session.cell.gripper.state()
        tip = runner.task.root.tip()
        return {"type": "tick", "tick": runner.tick_count, "t": round(now, 3),
                "step": tip.name if tip is not None else "", "tcp_mm": [round(float(v), 1) for v in tcp],
                "tcp_speed": round(tcp_speed, 2), "joint_speeds": [round(float(v), 2) for v in self._joint_speeds],
                "caps": self.caps, "gripper_width_mm": round(float(g.width_mm), 2),
                "gripper_load": round(float(g.load), 3)}

    def _send_tick(self, message: Message) -> None:
        """Publish a tick message with the events since the last one sent."""
        events = self.session.context.events.events
        new, self._events = events[self._events:], len(events)
        self.hub.publish({**message, "events": new})
        self.messages += 1
        self._unsent = None

    def _on_event(self, event: dict[str, Any]) -> None:
        """After each look, the world model as it now stands (also kept in the record's ``world.jsonl``)."""
        if event.get("event") != "observe":
            return
        world = self.session.context.world
        rows = world.summary(self.session.cell.clock.now()) if world is not None else []
        sample = {"t": event["t"], "rows": rows}
        self.hub.publish({"type": "world", **sample})
        _append_world(self.session.record.folder, sample)

    def close(self) -> None:
        """The last tick goes out even when the rate bound held it back: the page must show where the arm ended."""
        if self._unsent is not None:
            self._send_tick(self._unsent)
        self.images.close()


def _append_world(folder: Any, sample: dict[str, Any]) -> None:
    import json
    from pathlib import Path

    with (Path(folder) / "world.jsonl").open("a", encoding="utf-8") as f:
        f.write(json.dumps(sample, default=str) + "\n")

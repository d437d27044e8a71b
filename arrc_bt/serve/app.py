"""The station's ASGI app: the page, its JSON API and the live websocket (Starlette).

Routes (every response passes the station's redactor; with a token, every route but the page's static files
needs it):

====================================  =====================================================================
``GET /``                             the page (``/?token=T`` sets the token cookie and reloads without it)
``GET /api/state``                    the active run, the question waiting, the last outcome
``POST /api/plan``                    ``{"instruction"}`` or ``{"plan": "<json>"}`` (+ ``"scene"``): review
``POST /api/replan``                  ``{"preview"}``: plan again, told how the last run ended
``POST /api/run``                     ``{"preview", "confirm", "film"}``: run a reviewed plan (409 if busy)
``POST /api/stop``                    stop the active run: cancel, hold, retreat to the safe height
``POST /api/confirm``                 ``{"question", "yes"}``: answer a flagged step's confirmation
``GET /api/records``                  the runs folder's records
``GET /api/records/{name}``           one record's replay document
``GET /api/records/{name}/{video}``   a record's video
``WS /ws``                            the live feed (:mod:`arrc_bt.serve.live`)
====================================  =====================================================================
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
from http.cookies import SimpleCookie
from pathlib import Path
from typing import Any
from urllib.parse import parse_qs

from starlette.applications import Starlette
from starlette.requests import Request
from starlette.responses import FileResponse, JSONResponse, RedirectResponse, Response
from starlette.routing import Mount, Route, WebSocketRoute
from starlette.staticfiles import StaticFiles
from starlette.websockets import WebSocket, WebSocketDisconnect

from arrc_bt.serve import security
from arrc_bt.serve.station import Station, StationError

STATIC = Path(__file__).parent / "static"
log = logging.getLogger(__name__)


class Guard:
    """ASGI middleware: the token, the ``Host`` of a loopback station, and the websocket's origin
    (:mod:`arrc_bt.serve.security`)."""

    def __init__(self, app: Any, token: str | None, loopback: bool, redact: Any):
        self.app, self.token, self.loopback, self.redact = app, token, loopback, redact

    async def __call__(self, scope: dict[str, Any], receive: Any, send: Any) -> None:
        if scope["type"] not in ("http", "websocket"):
            return await self.app(scope, receive, send)
        headers = {k.decode("latin-1").lower(): v.decode("latin-1") for k, v in scope.get("headers", [])}
        why = self._refuse(scope, headers)
        if why is None:
            return await self.app(scope, receive, send)
        if scope["type"] == "websocket":
            await receive()                                   # websocket.connect
            await send({"type": "websocket.close", "code": 1008, "reason": why[:120]})
            return None
        body = json.dumps({"error": why}).encode()
        await send({"type": "http.response.start", "status": 403,
                    "headers": [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode())]})
        await send({"type": "http.response.body", "body": body})
        return None

    def _refuse(self, scope: dict[str, Any], headers: dict[str, str]) -> str | None:
        host = headers.get("host")
        if not security.host_ok(host, self.loopback):
            return f"Host {host!r}: this station answers only to loopback names"
        if scope["type"] == "websocket" and not security.origin_ok(headers.get("origin"), host):
            return f"websocket origin {headers.get('origin')!r}: not this station's page"
        path = scope.get("path", "")
        if not self.token or path == "/" or path.startswith("/static/"):
            return None
        return None if security.token_ok(_token_of(scope, headers), self.token) else "missing or wrong token"


def _token_of(scope: dict[str, Any], headers: dict[str, str]) -> str | None:
    if security.TOKEN_HEADER in headers:
        return headers[security.TOKEN_HEADER]
    cookie = SimpleCookie(headers.get("cookie", ""))
    if security.TOKEN_COOKIE in cookie:
        return cookie[security.TOKEN_COOKIE].value
    query = parse_qs(scope.get("query_string", b"").decode("latin-1"))
    return (query.get("token") or [None])[0]


class Safe(JSONResponse):
    """JSON with every secret blanked (the station's redactor)."""

    redact: Any = None

    def render(self, content: Any) -> bytes:
        return self.redact(content).encode("utf-8")


def create_app(station: Station, token: str | None = None, loopback: bool = True) -> Any:
    """The ASGI app of ``station``; ``token`` and ``loopback`` as :mod:`~arrc_bt.serve.security` describes."""

    class Reply(Safe):
        redact = staticmethod(station.redactor.dumps)

    def fail(err: Exception, status: int = 400) -> Response:
        return Reply({"error": str(err)}, status_code=getattr(err, "status", status))

    async def body(request: Request) -> dict[str, Any]:
        try:
            data = await request.json()
        except (ValueError, UnicodeDecodeError):
            raise StationError("request body: not JSON") from None
        if not isinstance(data, dict):
            raise StationError("request body: a JSON object is expected")
        return data

    async def call(fn: Any, *args: Any) -> Response:
        try:
            return Reply(await asyncio.to_thread(fn, *args))
        except StationError as err:
            return fail(err)
        except Exception as err:          # the environment (a broken knowledge store, a planner's service): say so
            log.exception("station: %s failed", getattr(fn, "__name__", fn))
            return Reply({"error": f"{type(err).__name__}: {err}".splitlines()[0][:500]}, status_code=500)

    async def page(request: Request) -> Response:
        given = request.query_params.get("token")
        if given is not None:
            response = RedirectResponse("/", status_code=303)
            if security.token_ok(given, token):
                response.set_cookie(security.TOKEN_COOKIE, given, httponly=True, samesite="strict")
            return response
        return FileResponse(STATIC / "index.html", headers={"Cache-Control": "no-store"})

    async def state(request: Request) -> Response:
        return Reply(station.state())

    async def plan(request: Request) -> Response:
        try:
            data = await body(request)
        except StationError as err:
            return fail(err)
        text = data.get("plan")
        if text is not None and not isinstance(text, str):
            text = json.dumps(text)
        return await call(station.preview, _str(data.get("instruction")), text, _str(data.get("scene")))

    async def replan(request: Request) -> Response:
        try:
            data = await body(request)
        except StationError as err:
            return fail(err)
        return await call(station.replan, str(data.get("preview", "")))

    async def run(request: Request) -> Response:
        try:
            data = await body(request)
        except StationError as err:
            return fail(err)
        confirm = data.get("confirm")
        return await call(station.start, str(data.get("preview", "")), None if confirm is None else bool(confirm),
                          bool(data.get("film", False)))

    async def stop(request: Request) -> Response:
        return Reply(await asyncio.to_thread(station.stop))

    async def confirm(request: Request) -> Response:
        try:
            data = await body(request)
        except StationError as err:
            return fail(err)
        return await call(station.answer, str(data.get("question", "")), bool(data.get("yes", False)))

    async def records(request: Request) -> Response:
        from arrc_bt.serve.replay import list_records

        return Reply({"runs": str(station.settings.runs), "records": list_records(station.settings.runs)})

    async def record(request: Request) -> Response:
        from arrc_bt.record_schema import RecordError
        from arrc_bt.serve.replay import replay

        try:
            folder = security.record_folder(station.settings.runs, request.path_params["name"])
            return Reply(await asyncio.to_thread(replay, folder))
        except PermissionError as err:
            return fail(err, 403)
        except FileNotFoundError as err:
            return fail(err, 404)
        except RecordError as err:
            return fail(err, 422)

    async def video(request: Request) -> Response:
        try:
            folder = security.record_folder(station.settings.runs, request.path_params["name"])
            name = request.path_params["file"]
            videos = {p.name: p for p in folder.iterdir() if p.suffix in (".mp4", ".webm") and p.is_file()}
            if name not in videos:                     # only the record's own videos, by exact name
                raise FileNotFoundError(f"video {name!r}: not in record {folder.name}")
            path = videos[name]
        except PermissionError as err:
            return fail(err, 403)
        except FileNotFoundError as err:
            return fail(err, 404)
        return FileResponse(path)

    async def live(ws: WebSocket) -> None:
        station.hub.bind(asyncio.get_running_loop())
        await ws.accept()
        queue = station.hub.attach()
        try:
            for text in [station.redactor.dumps(station.state()), *station.hub.catch_up()]:
                await ws.send_text(text)
            receiver = asyncio.create_task(_drain(ws))
            while not receiver.done():
                getter = asyncio.create_task(queue.get())
                done, _ = await asyncio.wait({getter, receiver}, return_when=asyncio.FIRST_COMPLETED)
                if getter in done:
                    await ws.send_text(getter.result())
                else:
                    getter.cancel()
        except (WebSocketDisconnect, RuntimeError):
            pass
        finally:
            station.hub.detach(queue)
            station.hub.publish(station.state())

    @contextlib.asynccontextmanager
    async def lifespan(app: Any) -> Any:
        station.hub.bind(asyncio.get_running_loop())
        yield
        station.stop("the station is shutting down")
        await asyncio.to_thread(station.wait, 30.0)

    app = Starlette(routes=[
        Route("/", page), Route("/api/state", state), Route("/api/plan", plan, methods=["POST"]),
        Route("/api/replan", replan, methods=["POST"]), Route("/api/run", run, methods=["POST"]),
        Route("/api/stop", stop, methods=["POST"]), Route("/api/confirm", confirm, methods=["POST"]),
        Route("/api/records", records), Route("/api/records/{name}", record),
        Route("/api/records/{name}/{file}", video), WebSocketRoute("/ws", live),
        Mount("/static", StaticFiles(directory=STATIC), name="static"),
    ], lifespan=lifespan)
    return Guard(app, token, loopback, station.redactor.dumps)


async def _drain(ws: WebSocket) -> None:
    """Read (and ignore) what the page sends, so a closed page is noticed."""
    while True:
        msg = await ws.receive()
        if msg["type"] == "websocket.disconnect":
            return


def _str(v: Any) -> str | None:
    return None if v is None else str(v)

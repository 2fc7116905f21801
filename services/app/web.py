"""The feeding app's web server (Starlette): the page, its scripts, the scene view, and one WebSocket per page.

Over the WebSocket the server sends ``{"type": "state", ...}`` (services/app/words.py's view) every
``PUSH_S`` and ``{"type": "reply", "id", "ok", "message"}`` for each command; the page sends
``{"type": "command", "id", "do": <action>, ...}``. An action outside :data:`ACTIONS`, or a message
that is not such JSON, gets an error reply and is logged; nothing moves on it.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import anyio
import zenoh
from starlette.applications import Starlette
from starlette.requests import Request
from starlette.responses import FileResponse, HTMLResponse, Response
from starlette.routing import Route, WebSocketRoute
from starlette.websockets import WebSocket, WebSocketDisconnect

from common.errors import ConfigError
from services.app.bridge import Bridge, Reply
from services.app.words import view

logger = logging.getLogger(__name__)

PAGE = Path(__file__).resolve().parent / "page"
OPEN_BUS_HIDDEN = 'id="open-bus" class="open-bus" role="alert" hidden>'
"""The page's open-bus banner as index.html has it, hidden: the server shows it on the open bus."""
PUSH_S = 0.1  # s of wall time between two state messages to a page (it counts 1 s of silence as a lost link)
WS_SOURCE = "the page's WebSocket"  # where a refused page message came from, in the app's error reports
ACTIONS = ("bite", "pause", "resume", "stop", "home", "reset", "speed", "distance")


def _number(msg: dict[str, Any], name: str) -> float:
    value = msg.get(name)
    if not isinstance(value, int | float) or isinstance(value, bool):
        raise ValueError(f"{name!r} must be a number, got {value!r}")
    return float(value)


def run_action(bridge: Bridge, msg: dict[str, Any]) -> Reply:
    """Carry out one command from a page (on a worker thread: it waits on the bus)."""
    do = msg.get("do")
    if do == "bite":
        return bridge.planner("start", cycles=1)
    if do in ("pause", "resume"):
        return bridge.planner(str(do))
    if do == "stop":
        return bridge.stop()  # a page's stop is sent on the event loop itself (:func:`make_app`), not here
    if do == "home":
        state = bridge.inputs().planner
        # Moving (running or paused): the planner's abort returns home slowly; at rest, its home command.
        return bridge.planner("abort" if state is not None and state.state in ("running", "paused") else "home")
    if do == "reset":
        if msg.get("confirmed") is not True:
            return Reply(False, "a reset needs the caregiver's confirmation")
        password = msg.get("password")
        return bridge.reset(password if isinstance(password, str) else None)
    if do == "speed":
        return bridge.planner("set", speed_scale=_number(msg, "value"))
    if do == "distance":
        return bridge.planner("set", mouth_distance=_number(msg, "value"))
    raise ValueError(f"unknown action {do!r}; known: {', '.join(ACTIONS)}")


def _log_stop(msg: dict[str, Any]) -> None:
    sent = msg.get("sent_at")
    if isinstance(sent, int | float) and not isinstance(sent, bool):
        logger.info(
            "stop: held %.0f ms after the page sent it (the page's clock against the app's)", time.time() * 1e3 - sent
        )


def page_html(*, open_bus: bool) -> str:
    """index.html, its open-bus banner shown when ``open_bus`` (ConfigError if the page lost the banner)."""
    html = (PAGE / "index.html").read_text(encoding="utf-8")
    if html.count(OPEN_BUS_HIDDEN) != 1:
        raise ConfigError(
            f"{PAGE / 'index.html'} must hold its open-bus banner once, as {OPEN_BUS_HIDDEN!r}: restore it"
        )
    return html.replace(OPEN_BUS_HIDDEN, OPEN_BUS_HIDDEN.replace(" hidden>", ">")) if open_bus else html


def make_app(
    bridge: Bridge, scene_png: Callable[[], bytes | None], *, limits: dict[str, float], open_bus: bool = False
) -> Starlette:
    """The app on ``bridge``; ``scene_png``: the latest scene render (None: none yet); ``limits``: the ranges the
    page offers (speed_min, distance_min, distance_max); ``open_bus``: the bus has no credentials or access control
    (``feeding demo --insecure``), and the page says at the top that anyone on it can move the arm."""
    page_html(open_bus=open_bus)  # a page without its banner fails here, at start, not at the first visit

    async def page(_: Request) -> Response:
        return HTMLResponse(page_html(open_bus=open_bus), headers={"Cache-Control": "no-store"})

    async def static(request: Request) -> Response:
        name = request.path_params["name"]
        if name not in ("app.js", "app.css"):
            return Response("not found", status_code=404)
        return FileResponse(PAGE / name, headers={"Cache-Control": "no-store"})

    async def scene(_: Request) -> Response:
        png = scene_png()
        if png is None:
            return Response("no scene yet", status_code=503)
        return Response(png, media_type="image/png", headers={"Cache-Control": "no-store"})

    async def socket(ws: WebSocket) -> None:
        await ws.accept()
        await ws.send_json(
            {
                "type": "hello",
                "limits": limits,
                "reset_needs_password": bridge.reset_needs_password,
                "open_bus": open_bus,
            }
        )

        async def push() -> None:
            while True:
                await ws.send_json({"type": "state", "server_time": time.time(), **view(bridge.inputs())})
                await asyncio.sleep(PUSH_S)

        async def command(msg: dict[str, Any], stop: zenoh.Handler | None = None) -> None:
            try:
                if stop is not None:  # sent already: wait for the planner's answer
                    reply = await anyio.to_thread.run_sync(bridge.stopped, stop)
                else:
                    reply = await anyio.to_thread.run_sync(run_action, bridge, msg)
            except ValueError as exc:
                reason = f"command refused: {exc}"
                bridge.rejects.report(WS_SOURCE, reason, len(json.dumps(msg)))
                reply = Reply(False, reason)
            await ws.send_json({"type": "reply", "id": msg.get("id"), "ok": reply.ok, "message": reply.message})

        pusher = asyncio.create_task(push())
        tasks: set[asyncio.Task[None]] = set()
        try:
            while True:
                text = await ws.receive_text()
                try:
                    msg = json.loads(text)
                    if not isinstance(msg, dict) or msg.get("type") != "command":
                        raise ValueError("expected {'type': 'command', 'do': ...}")
                except ValueError as exc:
                    bridge.rejects.report(WS_SOURCE, f"malformed message ignored: {exc}", len(text))
                    await ws.send_json({"type": "reply", "id": None, "ok": False, "message": f"malformed: {exc}"})
                    continue
                stop = None
                if msg.get("do") == "stop":
                    stop = bridge.hold()  # at once, here: not behind a worker thread, a slow command or the planner
                    _log_stop(msg)
                task = asyncio.create_task(command(msg, stop))  # a stop must not wait behind a slow command
                tasks.add(task)
                task.add_done_callback(tasks.discard)
        except WebSocketDisconnect:
            pass
        finally:
            pusher.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await pusher

    return Starlette(
        routes=[
            Route("/", page),
            Route("/static/{name}", static),
            Route("/scene.png", scene),
            WebSocketRoute("/ws", socket),
        ]
    )

"""Serve the viser client page and relay its websocket to a session's viser server.

viser has no authentication, so its servers listen on loopback only and the
browser reaches them through FastAPI, which checks the session's token first.
The client derives its websocket URL from the page URL without its trailing
slash (page ``/s/<token>/view/`` → websocket ``/s/<token>/view``) and offers a
``viser-v<version>`` subprotocol that must be forwarded both ways.

What the browser sends is allow-listed: a participant's view may send only its GUI
input (a control's new value) and its camera, a watcher's only its camera. Anything
else (viser's share-tunnel request, file uploads, scene clicks, text frames, bytes that
are not a viser message) is dropped and logged, never reaching viser.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import time
from collections.abc import Callable
from functools import cache
from pathlib import Path

import msgspec
import viser
import websockets
from fastapi import WebSocket, WebSocketDisconnect
from websockets.asyncio.client import connect

logger = logging.getLogger(__name__)


PARTICIPANT_MESSAGES = frozenset({"GuiUpdateMessage", "ViewerCameraMessage"})
"""What a participant's viser client sends (viser ``client/src``): a control's value
(sliders, checkbox, the Submit button) and its camera. Every other client message, the
share request among them, is dropped."""
_LOGGED_DROPS = 5
"""Dropped messages logged one by one per connection (then only counted)."""
WATCHER_MESSAGES = frozenset({"ViewerCameraMessage"})
"""What a read-only watcher's client may send: its camera only (no GUI input)."""


def _message_type(raw: bytes) -> tuple[str | None, object]:
    try:
        message = msgspec.msgpack.decode(raw)
    except msgspec.DecodeError:
        return None, None
    if not isinstance(message, dict) or not isinstance(message.get("type"), str):
        return None, None
    return str(message["type"]), message


def participant_may_send(raw: bytes) -> bool:
    """Whether a participant's client message reaches viser (a GUI update may change
    only a control's value, not its range or label)."""
    kind, message = _message_type(raw)
    if kind not in PARTICIPANT_MESSAGES:
        return False
    if kind == "GuiUpdateMessage":
        updates = message.get("updates") if isinstance(message, dict) else None
        return isinstance(updates, dict) and set(updates) == {"value"}
    return True


def watcher_may_send(raw: bytes) -> bool:
    """Whether a read-only watcher's client message reaches viser."""
    kind, _ = _message_type(raw)
    return kind in WATCHER_MESSAGES


@cache
def client_html() -> str:
    """The viser client page shipped inside the viser package (one self-contained file)."""
    path = Path(viser.__file__).parent / "client" / "build" / "index.html"
    return path.read_text(encoding="utf-8")


async def relay(
    websocket: WebSocket,
    port: int,
    host: str = "127.0.0.1",
    *,
    forward: Callable[[bytes], bool],
    who: str = "participant",
    until: float | None = None,
) -> None:
    """Relay ``websocket`` (already authorised) to the viser server at ``host:port``.

    Args:
        forward: decides which of the browser's binary messages reach viser
            (:func:`participant_may_send`, :func:`watcher_may_send`); the others, and
            every text frame, are dropped and logged.
        who: names the client in the log of what was dropped.
        until: Unix time at which the relay ends (a watch link's expiry); never when None.
    """
    offered = list(websocket.scope.get("subprotocols", []))
    try:
        upstream_cm = connect(
            f"ws://{host}:{port}",
            subprotocols=offered or None,  # type: ignore[arg-type]
            max_size=None,
            compression=None,
            open_timeout=10,
        )
        upstream = await upstream_cm.__aenter__()
    except (OSError, websockets.exceptions.WebSocketException, TimeoutError):
        logger.warning("viewer on port %d unreachable", port)
        await websocket.close(code=1011)
        return
    try:
        await websocket.accept(subprotocol=upstream.subprotocol)

        dropped = 0

        async def to_upstream() -> None:
            nonlocal dropped
            while True:
                message = await websocket.receive()
                if message["type"] == "websocket.disconnect":
                    return
                raw = message.get("bytes")
                if raw is not None and forward(raw):
                    await upstream.send(raw)
                    continue
                dropped += 1
                if dropped <= _LOGGED_DROPS:
                    kind = "text" if raw is None else _message_type(raw)[0] or "undecodable"
                    logger.warning("dropped a %s's %r message to the viewer", who, kind[:64])

        async def to_client() -> None:
            async for data in upstream:
                if isinstance(data, bytes):
                    await websocket.send_bytes(data)
                else:
                    await websocket.send_text(data)

        tasks = [asyncio.create_task(to_upstream()), asyncio.create_task(to_client())]
        timeout = None if until is None else max(0.0, until - time.time())
        done, pending = await asyncio.wait(
            tasks, return_when=asyncio.FIRST_COMPLETED, timeout=timeout
        )
        for task in pending:
            task.cancel()
        for task in done:
            exc = task.exception()
            if exc is not None and not isinstance(
                exc, WebSocketDisconnect | websockets.exceptions.ConnectionClosed
            ):
                logger.warning("viewer relay ended: %r", exc)
        if dropped > _LOGGED_DROPS:
            logger.warning("dropped %d messages of a %s to the viewer in all", dropped, who)
    finally:
        await upstream_cm.__aexit__(None, None, None)
        with contextlib.suppress(RuntimeError, WebSocketDisconnect):
            await websocket.close()

"""Serve the viser client page and relay its websocket to a session's viser server.

viser has no authentication, so its servers listen on loopback only and the
browser reaches them through FastAPI, which checks the session's token first.
The client derives its websocket URL from the page URL without its trailing
slash (page ``/s/<token>/view/`` → websocket ``/s/<token>/view``) and offers a
``viser-v<version>`` subprotocol that must be forwarded both ways.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
from collections.abc import Callable
from functools import cache
from pathlib import Path

import viser
import websockets
from fastapi import WebSocket, WebSocketDisconnect
from websockets.asyncio.client import connect

logger = logging.getLogger(__name__)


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
    forward: Callable[[bytes], bool] | None = None,
) -> None:
    """Relay ``websocket`` (already authorised) to the viser server at ``host:port``.

    Args:
        forward: decides which of the browser's binary messages reach viser (all when
            None); a read-only watcher's view drops its GUI input this way.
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

        async def to_upstream() -> None:
            while True:
                message = await websocket.receive()
                if message["type"] == "websocket.disconnect":
                    return
                if message.get("bytes") is not None:
                    if forward is None or forward(message["bytes"]):
                        await upstream.send(message["bytes"])
                elif message.get("text") is not None:
                    await upstream.send(message["text"])

        async def to_client() -> None:
            async for data in upstream:
                if isinstance(data, bytes):
                    await websocket.send_bytes(data)
                else:
                    await websocket.send_text(data)

        tasks = [asyncio.create_task(to_upstream()), asyncio.create_task(to_client())]
        done, pending = await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
        for task in pending:
            task.cancel()
        for task in done:
            exc = task.exception()
            if exc is not None and not isinstance(
                exc, WebSocketDisconnect | websockets.exceptions.ConnectionClosed
            ):
                logger.warning("viewer relay ended: %r", exc)
    finally:
        await upstream_cm.__aexit__(None, None, None)
        with contextlib.suppress(RuntimeError):
            await websocket.close()

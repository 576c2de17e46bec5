"""Long-lived answers (issue 28): a recording followed as it grows, a study's recordings as
one stream, Server-Sent Events. What every one of them shares is here, so that each is
bounded in the same way:

- a slot: at most `max_streams_per_user` open per user, follow and event streams
  together. The slot is taken when the answer starts and given back when it ends, however
  it ends; above the cap the answer is a 429 problem+json naming the setting.
- no buffer beyond one chunk: a source yields the next chunk only after the previous one
  was handed to the server, and the server (uvicorn) makes `send` wait while its write
  buffer is full, so a slow reader slows the source instead of filling memory.
- a send timeout: a reader that has not taken a chunk within `stream_send_timeout_s` is
  cut off (the response ends without its last chunk, so an HTTP client sees a truncated
  body, not a complete one, and the server closes the connection).
- a disconnect ends the stream at once: the answer listens for `http.disconnect` beside
  the source and cancels it, which closes its file descriptors and frees its slot; no
  thread is involved (sources read inline and sleep on the event loop).

The idle limit (`stream_idle_s`) is the sources' own: only they know what counts as new.
"""
from __future__ import annotations

import logging
from collections import defaultdict
from typing import AsyncIterator, Optional

import anyio
from starlette.responses import Response
from starlette.types import Receive, Scope, Send

from .errors import problem

log = logging.getLogger("frazil.service")


class StreamSlots:
    """Open streams per user. Only touched on the event loop, so a plain dict is enough."""

    def __init__(self, per_user: int):
        self.per_user = per_user
        self.open: dict[int, int] = defaultdict(int)

    def take(self, user_id: int) -> bool:
        if self.open[user_id] >= self.per_user:
            return False
        self.open[user_id] += 1
        return True

    def give_back(self, user_id: int) -> None:
        self.open[user_id] -= 1
        if self.open[user_id] <= 0:
            del self.open[user_id]

    def total(self) -> int:
        return sum(self.open.values())


def slots_of(ctx) -> StreamSlots:
    """The service's stream slots, made at the first stream. Kept on the Context (the one
    object a running service has per application) without a field there, so that this
    module is all a new kind of stream needs."""
    slots = getattr(ctx, "stream_slots", None)
    if slots is None:
        slots = ctx.stream_slots = StreamSlots(ctx.settings.max_streams_per_user)
    return slots


class LiveStream(Response):
    """A chunked answer from `source()`, an async iterator of bytes that a subclass gives;
    `close()` frees what the subclass holds (called whatever happens)."""

    def __init__(self, slots: StreamSlots, user_id: int, send_timeout_s: float, *, media_type: str,
                 headers: Optional[dict] = None):
        super().__init__(content=None, status_code=200, media_type=media_type,
                         headers={"cache-control": "no-cache", "x-accel-buffering": "no", **(headers or {})})
        del self.headers["content-length"]        # chunked: the length is not known
        self.slots, self.user_id, self.send_timeout_s = slots, user_id, send_timeout_s
        self.cut_off = False

    def source(self) -> AsyncIterator[bytes]:  # pragma: no cover - abstract
        raise NotImplementedError

    def close(self) -> None:
        pass

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        try:
            if not self.slots.take(self.user_id):
                await problem(429, f"too many open streams: at most max_streams_per_user = {self.slots.per_user} "
                                   "follow and event streams per user at once (FRAZIL_MAX_STREAMS_PER_USER); "
                                   "close one first")(scope, receive, send)
                return
            try:
                await self._stream(scope, receive, send)
            finally:
                self.slots.give_back(self.user_id)
        finally:
            self.close()

    async def _stream(self, scope: Scope, receive: Receive, send: Send) -> None:
        async with anyio.create_task_group() as tg:
            async def disconnected() -> None:
                while (await receive())["type"] != "http.disconnect":
                    pass
                tg.cancel_scope.cancel()

            tg.start_soon(disconnected)
            await send({"type": "http.response.start", "status": self.status_code, "headers": self.raw_headers})
            try:
                source = self.source()
                try:
                    async for chunk in source:
                        with anyio.fail_after(self.send_timeout_s):
                            await send({"type": "http.response.body", "body": chunk, "more_body": True})
                finally:
                    await source.aclose()
                await send({"type": "http.response.body", "body": b"", "more_body": False})
            except TimeoutError:
                # Left without the last chunk on purpose: the reader sees a cut, not an end.
                self.cut_off = True
                log.info("%s %s: the reader took no data for stream_send_timeout_s = %g s: cut off",
                         scope.get("method"), scope.get("path"), self.send_timeout_s)
            tg.cancel_scope.cancel()

    def __del__(self):  # an answer that was never sent (the client went away first)
        self.close()

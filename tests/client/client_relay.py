"""A real HTTP relay between the client and the real service, for the client's stream tests
(issue 28): it forwards every request as it is and streams every answer back chunk by chunk,
counts the requests, and on demand does what a proxy or an older service in between does:
refuses the event routes (404, as a service without them answers), or cuts the first event
stream's connection inside an event (as a dropped connection does). It never makes up an
answer of the service's own."""
from __future__ import annotations

import collections
import http.server
import json
import socket
import threading
from typing import Optional

import httpx

HOP = {"connection", "keep-alive", "transfer-encoding", "content-length", "te", "trailer", "upgrade",
       "proxy-connection", "host"}


class Relay:
    def __init__(self, upstream: str, refuse_events: bool = False, cut_events_after: Optional[int] = None):
        self.upstream = upstream.rstrip("/")
        self.refuse_events = refuse_events
        self.cut_events_after = cut_events_after  # events sent on the first event stream before the cut
        self.requests: list[tuple[str, str, dict]] = []
        self.cuts = 0
        self._lock = threading.Lock()
        relay = self

        class Handler(http.server.BaseHTTPRequestHandler):
            protocol_version = "HTTP/1.1"

            def log_message(self, *args) -> None:
                pass

            def do_GET(self):
                relay._forward(self)

            do_POST = do_DELETE = do_PUT = do_PATCH = do_GET

        self.server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.server.daemon_threads = True
        self.url = f"http://127.0.0.1:{self.server.server_address[1]}"
        self._http = httpx.Client(timeout=httpx.Timeout(30.0, read=None))
        self._thread = threading.Thread(target=self.server.serve_forever, daemon=True)
        self._thread.start()

    def count(self, method: str, path: str) -> int:
        with self._lock:
            return sum(1 for m, p, _ in self.requests if m == method and p.split("?")[0] == path)

    def paths(self) -> collections.Counter:
        with self._lock:
            return collections.Counter(f"{m} {p.split('?')[0]}" for m, p, _ in self.requests)

    def headers_of(self, method: str, path: str) -> list[dict]:
        with self._lock:
            return [h for m, p, h in self.requests if m == method and p.split("?")[0] == path]

    def _forward(self, h: http.server.BaseHTTPRequestHandler) -> None:
        headers = {k: v for k, v in h.headers.items() if k.lower() not in HOP}
        n = int(h.headers.get("Content-Length") or 0)
        body = h.rfile.read(n) if n else None
        with self._lock:
            self.requests.append((h.command, h.path, {k.lower(): v for k, v in headers.items()}))
        is_events = h.path.split("?")[0].endswith("/events")
        if is_events and self.refuse_events:
            data = json.dumps({"type": "about:blank", "title": "Not Found", "status": 404,
                               "detail": "Not Found"}).encode()
            h.send_response(404)
            h.send_header("Content-Type", "application/problem+json")
            h.send_header("Content-Length", str(len(data)))
            h.end_headers()
            h.wfile.write(data)
            return
        cut = None
        if is_events and self.cut_events_after is not None:
            with self._lock:
                if self.cuts == 0:
                    self.cuts, cut = 1, self.cut_events_after
        with self._http.stream(h.command, self.upstream + h.path, headers=headers, content=body) as r:
            h.send_response(r.status_code)
            for k, v in r.headers.multi_items():
                if k.lower() not in HOP:
                    h.send_header(k, v)
            if r.status_code in (204, 304):  # no body, not even an empty chunked one
                h.end_headers()
                return
            h.send_header("Transfer-Encoding", "chunked")
            h.end_headers()
            sent = b""
            for chunk in r.iter_raw():
                if cut is not None:
                    sent += chunk
                    # Cut one byte short of the end of event cut+1: its fields (its id
                    # among them) have arrived, its closing blank line has not.
                    ends = [i for i in range(len(sent) - 1) if sent[i:i + 2] == b"\n\n" and
                            not sent[sent.rfind(b"\n", 0, i) + 1:i].startswith(b":")]
                    if len(ends) > cut:
                        part = sent[len(sent) - len(chunk):ends[cut] + 1]
                        if part:
                            h.wfile.write(b"%x\r\n%s\r\n" % (len(part), part))
                        h.wfile.flush()
                        h.connection.shutdown(socket.SHUT_RDWR)
                        h.close_connection = True
                        return
                if chunk:
                    h.wfile.write(b"%x\r\n%s\r\n" % (len(chunk), chunk))
                    h.wfile.flush()
            h.wfile.write(b"0\r\n\r\n")
            h.wfile.flush()

    def close(self) -> None:
        self.server.shutdown()
        self.server.server_close()
        self._http.close()

"""The engines the service knows (proto/keys.md): their liveliness, their announcements,
and the claims that bind an engine id to one worker process.

- `frazil/v1/engines/*` liveliness (with history, so tokens alive at start-up are seen),
  plus one liveliness get at start-up: a token seen is an engine alive; a token that
  vanishes is an engine gone (the gone set), whose running job the maintenance re-queues
  after a short grace (maintenance.py).
- An engine id is bound to the secret of its first work request (a claim) for as long as
  that process asks for work or reports on its job; a request under a bound id with
  another secret is refused with an error reply and gets nothing, idle worker or busy
  (issue 27, finding 1).
- /v1/engines lists to users only engines that proved themselves (alive and holding a
  claim), at most MAX_LISTED; the service tracks at most MAX_ENGINES (finding 9).
"""
from __future__ import annotations

import hashlib
import logging
import threading
import time
from dataclasses import dataclass
from typing import Callable, Optional

log = logging.getLogger("frazil.dispatch")

# Issue 27, finding 1: how long an engine id stays bound to its process's secret without a
# work request or a checked status or statistic from it. An idle worker asks every poll
# interval (1 s by default), a busy one reports about every second.
CLAIM_IDLE_S = 30.0
# Issue 27, finding 9: engines tracked (liveliness tokens and claims), and listed to users.
MAX_ENGINES = 1024
MAX_LISTED = 256


class WorkRefused(Exception):
    """A work request the service refuses; its text is the error reply the worker logs."""


def secret_hash(secret: str) -> Optional[str]:
    return hashlib.sha256(secret.encode()).hexdigest() if secret else None


@dataclass
class EngineInfo:
    engine_id: str
    alive_since: float
    host: str = ""
    version: str = ""
    commit: str = ""
    threads: int = 0
    last_request: Optional[float] = None


@dataclass
class _Claim:
    """An engine id bound to one process: the hash of its secret, and when it last spoke."""
    secret_hash: str
    seen: float  # time.monotonic()


class EngineRegistry:
    """Engines alive (liveliness), their announcements, their claims, and the ids seen to go.

    `drop(reason)` counts a refused work request (frazil_fabric_dropped_messages);
    `on_gone(engine_id)` is told when a liveliness token vanishes."""

    def __init__(self, metrics=None, drop: Callable[[str], str] = lambda reason: reason,
                 on_gone: Callable[[str], None] = lambda engine_id: None):
        self.metrics, self._drop, self.on_gone = metrics, drop, on_gone
        self.session = None  # the service's Zenoh session, once it is open (dispatch.py)
        self.engines: dict[str, EngineInfo] = {}
        self._gone: set[str] = set()
        # Jobs handed out per engine id since the service started. Kept apart from
        # self.engines: a worker's first work request can arrive before its liveliness
        # token is seen (two Zenoh paths), and that job must count too.
        self._jobs_run: dict[str, int] = {}
        self._lock = threading.RLock()        # engines dict
        self._claims: dict[str, _Claim] = {}  # engine id -> its process (finding 1)

    # ------------------------------------------------------------------ queries

    def alive_engines(self) -> list[EngineInfo]:
        with self._lock:
            return list(self.engines.values())

    def jobs_run(self, engine_id: str) -> int:
        """Jobs handed out to engine_id since the service started."""
        with self._lock:
            return self._jobs_run.get(engine_id, 0)

    def is_alive(self, engine_id: str) -> bool:
        """Its liveliness token is seen, or (when too many engines are tracked for its token to
        be) its claim is fresh."""
        with self._lock:
            # A token seen to go (self._gone) outweighs a claim: the service's own checks of
            # offers still in transfer refresh a claim after its engine has gone.
            return engine_id in self.engines or (engine_id not in self._gone and self._claim_fresh(engine_id))

    def proven(self, engine_id: str) -> bool:
        """Alive and bound to a process that asks for work or reports on its job: what users
        see in /v1/engines (issue 27, finding 9)."""
        with self._lock:
            return engine_id in self.engines and self._claim_fresh(engine_id)

    def listed_engines(self, everyone: bool) -> list[EngineInfo]:
        """/v1/engines: for an admin every tracked engine (at most MAX_ENGINES), else the
        MAX_LISTED longest-alive proven ones; sorted by id."""
        with self._lock:
            alive = list(self.engines.values())
            if not everyone:
                alive = sorted((e for e in alive if self._claim_fresh(e.engine_id)),
                               key=lambda e: e.alive_since)[:MAX_LISTED]
        return sorted(alive, key=lambda e: e.engine_id)

    def _claim_fresh(self, engine_id: str) -> bool:
        claim = self._claims.get(engine_id)
        return claim is not None and time.monotonic() - claim.seen < CLAIM_IDLE_S

    def _room_for_engine(self) -> bool:
        """Under self._lock: whether one more engine may be tracked; when full, an engine
        that never proved itself (no fresh claim) makes room, the oldest first (finding 9)."""
        if len(self.engines) < MAX_ENGINES:
            return True
        unproven = [e for e in self.engines.values() if not self._claim_fresh(e.engine_id)]
        if not unproven:
            return False
        del self.engines[min(unproven, key=lambda e: e.alive_since).engine_id]
        return True

    # ------------------------------------------------------------------ work requests

    def requested(self, engine_id: str, now: float) -> None:
        """engine_id asked for work (its /v1/engines last_request)."""
        with self._lock:
            info = self.engines.get(engine_id)
            if info is not None:
                info.last_request = now

    def handed_out(self, engine_id: str) -> None:
        """A job went to engine_id (its /v1/engines jobs_run)."""
        with self._lock:
            self._jobs_run[engine_id] = self._jobs_run.get(engine_id, 0) + 1

    # ------------------------------------------------------------------ claims (finding 1)

    def claim(self, eid: str, presented: str) -> None:
        """Binds eid to this secret if it is free, refreshes it if it is this secret's, and
        raises WorkRefused if another process holds it (issue 27, finding 1: a peer asking
        under an idle worker's id got that worker's job and stranded it)."""
        now = time.monotonic()
        with self._lock:
            claim = self._claims.get(eid)
            if claim is not None and claim.secret_hash != presented and now - claim.seen < CLAIM_IDLE_S:
                refused = True
            else:
                refused = False
                if claim is None and len(self._claims) >= MAX_ENGINES:
                    for other in [k for k, c in self._claims.items() if now - c.seen >= CLAIM_IDLE_S]:
                        del self._claims[other]
                    if len(self._claims) >= MAX_ENGINES:
                        self._drop("wrong_engine")
                        raise WorkRefused(f"engine id {eid}: {MAX_ENGINES} engines are serving this service "
                                          "already (MAX_ENGINES); try again later")
                self._claims[eid] = _Claim(presented, now)
        if refused:
            log.warning("work request under engine id %s with another secret than the process that holds that "
                        "id: refused (someone else asks under %s)", eid, eid)
            self._drop("wrong_engine")
            raise WorkRefused(f"engine id {eid} is held by another worker process (its work requests carry another "
                              f"secret); start this worker with an --engine-id of its own")

    def claim_seen(self, engine_id: str, secret_hash: Optional[str]) -> None:
        """A checked message of a job handed to (engine_id, secret_hash): its claim is fresh
        (made again after a service restart, from the job's stored secret hash)."""
        if not secret_hash:
            return
        with self._lock:
            claim = self._claims.get(engine_id)
            if claim is None and engine_id in self._gone:
                return  # its process went (liveliness): nothing to make again
            if claim is None and len(self._claims) < MAX_ENGINES:
                self._claims[engine_id] = _Claim(secret_hash, time.monotonic())
            elif claim is not None and claim.secret_hash == secret_hash:
                claim.seen = time.monotonic()

    # ------------------------------------------------------------------ liveliness and announcements

    def on_liveliness(self, sample) -> None:
        import zenoh
        from frazil_proto import keys
        try:
            eid = keys.parse_engine_key(str(sample.key_expr))
        except ValueError:
            return
        if sample.kind == zenoh.SampleKind.PUT:
            with self._lock:
                self._gone.discard(eid)
                if eid not in self.engines and not self._room_for_engine():
                    log.warning("engine %s: not tracked, %d engines are (MAX_ENGINES); its work requests "
                                "still count", eid, len(self.engines))
                    return
                if eid not in self.engines:
                    self.engines[eid] = EngineInfo(eid, time.time())
            log.info("engine %s alive", eid)
            threading.Thread(target=self._fetch_announcement, args=(eid,), daemon=True).start()
        else:
            with self._lock:
                self.engines.pop(eid, None)
                # Its process is gone: the id is free for the next process that asks (a
                # worker restarted with the same --engine-id).
                self._claims.pop(eid, None)
                if len(self._gone) > MAX_ENGINES:
                    self._gone.clear()
                self._gone.add(eid)  # so a late start-up liveliness get does not revive it
            log.warning("engine %s gone", eid)
            self.on_gone(eid)
        self._gauge()

    def initial_engines(self) -> None:
        """The liveliness get at start-up (the subscriber's history gives the same tokens;
        this also covers a router that does not replay them)."""
        from frazil_proto import keys
        try:
            replies = list(self.session.liveliness().get(keys.ENGINES_WILDCARD, timeout=2.0))
        except Exception as e:  # noqa: BLE001
            log.debug("liveliness get: %s", e)
            return
        for r in replies:
            if r.ok is None:
                continue
            try:
                eid = keys.parse_engine_key(str(r.ok.key_expr))
            except ValueError:
                continue
            with self._lock:
                new = eid not in self.engines and eid not in self._gone and self._room_for_engine()
                if new:
                    self.engines[eid] = EngineInfo(eid, time.time())
            if new:
                log.info("engine %s alive (liveliness get)", eid)
                self._fetch_announcement(eid)
        self._gauge()

    def _fetch_announcement(self, eid: str) -> None:
        from frazil_proto import codec, keys
        try:
            for reply in self.session.get(keys.engine(eid), timeout=3.0):
                if reply.ok is None:
                    continue
                try:
                    ann = codec.decode_announcement(reply.ok.payload.to_bytes())
                except codec.WireError:
                    continue
                with self._lock:
                    info = self.engines.get(eid)
                    if info is not None:
                        info.host, info.version, info.threads, info.commit = ann.host, ann.version, ann.threads, ann.commit
                return
        except Exception as e:  # noqa: BLE001 - the session may be closing
            log.debug("announcement of %s: %s", eid, e)

    def _gauge(self) -> None:
        if self.metrics is not None:
            self.metrics.engines_alive.set(len(self.engines))

"""Files over the fabric, the service's side (proto/keys.md, "Files over the fabric";
the contract is frazil_proto.file_transfer).

A worker that does not share DATA offers every file it writes; the service fetches each
offer, chunk by chunk, from the worker's queryable and keeps it under DATA/jobs/{id}/ as
a worker on a shared DATA would have written it, so REST, plots and the recorder do not
know the difference. In the other direction, a job handed to such a worker lists its
inputs (a packing, the checkpoint and snapshots to resume from) and the worker fetches
them from the service's queryable `frazil/v1/jobs/{id}/inputs`.

Why the service fetches rather than the worker pushing: the side that stores decides the
pace (one chunk in flight, at background priority, at most `transfer_rate` bytes/s), so
a worker never floods the router or waits on a slow service, and resuming after an
interruption needs no agreement: the service asks again from the length it holds. Its
transfer state lives next to the file (DATA/jobs/{id}/.transfer/NAME.json and .part), so
a restarted service carries on where it stopped.

Only offers of a job's current assignment (engine and token, as for statuses) are
fetched; a finished run counts as finished once result.h5 and result.xdmf are here, and
its final checkpoint.h5 (offered just before them) is no longer on its way.
"""
from __future__ import annotations

import hashlib
import json
import logging
import os
import pathlib
import shutil
import threading
import time
from collections import deque
from typing import Optional

from frazil_proto import file_transfer as ft

log = logging.getLogger("frazil.transfer")

CHECKPOINT = ft.CHECKPOINT_FILE
# Files whose arrival may complete a finished run: its result files, and its final
# checkpoint, which the worker offers just before result.h5 (a continuation starts from it).
FINISH_AFTER = (*ft.RESULT_FILES, CHECKPOINT)

# A chunk is asked for again this many times (1 s apart) before the offer is left for
# later (a worker cut off, or gone: its job is then re-queued anyway).
_TRIES = 30


def _flat(name: str) -> str:
    return name.replace("/", "__")


class FileTransfers:
    def __init__(self, dispatcher):
        self.d = dispatcher
        self.settings = dispatcher.settings
        self._cv = threading.Condition()
        self._queue: deque[ft.Offer] = deque()
        self._newest: dict[tuple[str, str], int] = {}      # (job, name) -> newest offer's seq
        self._finishing: dict[str, tuple[str, str, str]] = {}  # job -> (engine, token, message)
        self._stop = threading.Event()
        self._thread: Optional[threading.Thread] = None
        self._sha_cache: dict[str, tuple[int, int, str]] = {}  # path -> (size, mtime_ns, sha256)
        self._ended: dict[str, str] = {}  # job -> token of the interrupted assignment that gave it back
        self._inflight: dict[tuple[str, str], int] = {}  # (job, name) -> offers queued or being fetched

    # ------------------------------------------------------------------ life cycle

    def declarations(self, session) -> list:
        from frazil_proto import keys
        return [session.declare_subscriber(keys.job_wildcard("files"), self._on_offer),
                session.declare_queryable(keys.job_wildcard("inputs"), self._on_input_query)]

    def load(self) -> None:
        """What a previous service process had begun: before any work request is answered,
        so a finished job whose result is on its way is not taken for a lost one."""
        self._resume_from_disk()

    def start(self) -> None:
        self._thread = threading.Thread(target=self._loop, name="frazil-transfers", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        with self._cv:
            self._cv.notify_all()
        if self._thread is not None:
            self._thread.join(timeout=15)

    def _transfer_dir(self, job_id: str) -> pathlib.Path:
        return self.settings.job_dir(job_id) / ".transfer"

    def _resume_from_disk(self) -> None:
        """Transfers and finishes a previous service process had begun (running jobs only:
        the others' are stale)."""
        from sqlalchemy import select
        from . import queue as q
        from .models import Job
        with self.d.db.read() as s:
            running = s.execute(select(Job.id).where(Job.state == q.RUNNING)).scalars().all()
        for job_id in running:
            tdir = self._transfer_dir(job_id)
            if not tdir.is_dir():
                continue
            fin = tdir / "finish.json"
            if fin.is_file():
                try:
                    doc = json.loads(fin.read_text())
                    self._finishing[job_id] = (doc["engine_id"], doc["token"], doc.get("message", ""))
                except (ValueError, KeyError, OSError):
                    pass
            offers = []
            for state in tdir.glob("*.json"):
                if state.name == "finish.json":
                    continue
                try:
                    offers.append(ft.Offer(**json.loads(state.read_text())))
                except (ValueError, TypeError, OSError):
                    continue
            for o in sorted(offers, key=lambda o: o.seq):  # a file's newest last: it supersedes
                log.info("job %s: resuming the transfer of %s (%d bytes here)", job_id, o.name,
                         self._part(o).stat().st_size if self._part(o).exists() else 0)
                self._enqueue(o)
            self._maybe_finish(job_id)

    # ------------------------------------------------------------------ offers (worker -> service)

    def _on_offer(self, sample) -> None:
        from frazil_proto import keys
        key = str(sample.key_expr)
        try:
            key_job, topic = keys.parse_job_key(key)
            o = ft.decode_offer(sample.payload.to_bytes())
        except ValueError as e:
            log.warning("dropped a file offer on %s: %s", key, e)
            self.d._drop("undecodable")
            return
        if o.job_id != key_job or topic != "files":
            self.d._drop("bad_key")
            return
        why = self._why_not(o)
        if why is not None:
            if why != "late":
                self.d._drop(why)
                self.d.revoke_if_stale(o.job_id, o.token)
                log.warning("dropped the offer of %s of job %s from engine %r: %s", o.name, o.job_id, o.engine_id, why)
            return
        tdir = self._transfer_dir(o.job_id)
        tdir.mkdir(parents=True, exist_ok=True)
        self._state(o).write_text(json.dumps(o.__dict__))
        self._enqueue(o)

    def _enqueue(self, o: ft.Offer) -> None:
        with self._cv:
            k = (o.job_id, o.name)
            if o.seq >= self._newest.get(k, -1):
                self._newest[k] = o.seq
            self._queue.append(o)
            self._inflight[k] = self._inflight.get(k, 0) + 1
            self._cv.notify_all()

    def _part(self, o: ft.Offer) -> pathlib.Path:
        """The bytes of this very offer fetched so far (a newer offer of the file starts anew)."""
        return self._transfer_dir(o.job_id) / f"{_flat(o.name)}.{o.engine_id}.{o.seq}.part"

    def _state(self, o: ft.Offer) -> pathlib.Path:
        """This offer, kept until its file is here (a restarted service fetches it on)."""
        return self._transfer_dir(o.job_id) / f"{_flat(o.name)}.{o.engine_id}.{o.seq}.json"

    def _drop_older(self, o: ft.Offer) -> None:
        """The parts and states of the same file's older offers (a newer one's stay)."""
        for f in self._transfer_dir(o.job_id).glob(f"{_flat(o.name)}.*"):
            fields = f.name[len(_flat(o.name)) + 1:].rsplit(".", 2)  # engine, seq, part|json
            if len(fields) == 3 and fields[1].isdigit() and (fields[0] != o.engine_id or int(fields[1]) < o.seq):
                f.unlink(missing_ok=True)

    def _loop(self) -> None:
        while not self._stop.is_set():
            with self._cv:
                while not self._queue and not self._stop.is_set():
                    self._cv.wait(1.0)
                if self._stop.is_set():
                    return
                o = self._queue.popleft()
                superseded = self._newest.get((o.job_id, o.name), -1) > o.seq
            try:
                if not superseded:
                    self._fetch(o)
            except Exception:  # noqa: BLE001 - one bad transfer must not stop the others
                log.exception("job %s: transfer of %s", o.job_id, o.name)
            finally:
                with self._cv:
                    k = (o.job_id, o.name)
                    self._inflight[k] -= 1
                    if not self._inflight[k]:
                        del self._inflight[k]
            if o.name in FINISH_AFTER:
                try:
                    self._maybe_finish(o.job_id)
                except Exception:  # noqa: BLE001
                    log.exception("job %s: finishing after %s", o.job_id, o.name)

    def interrupted(self, job_id: str, token: str) -> None:
        """The job's assignment ended with an interruption (status Queued): its last
        checkpoint, offered just before, may still be fetched and stored until the job is
        handed out again."""
        with self._cv:
            self._ended[job_id] = token
            if len(self._ended) > 10000:
                self._ended.pop(next(iter(self._ended)))

    def _why_not(self, o: ft.Offer) -> Optional[str]:
        """None when the offer may be fetched and stored: it is the job's current assignment's,
        or that of the interruption that just gave the job back (nothing handed out since)."""
        why = self.d._holds(o.job_id, o.engine_id, o.token)
        if why == "not_running":
            with self._cv:
                if self._ended.get(o.job_id) == o.token:
                    return None
        return why

    def _current(self, o: ft.Offer) -> bool:
        return self._why_not(o) is None

    def _fetch(self, o: ft.Offer) -> None:
        import zenoh
        state = self._state(o)
        part = self._part(o)
        if not self._current(o):
            return
        self._drop_older(o)
        # What a previous attempt (or service process) fetched of this very offer stays.
        have = part.stat().st_size if part.exists() else 0
        if have > o.size:
            part.unlink()
            have = 0
        h = ft.hash_file(part) if have else hashlib.sha256()
        rate = self.settings.transfer_rate
        started, fetched = time.monotonic(), 0
        with open(part, "ab") as out:
            offset = have
            while offset < o.size:
                if self._stop.is_set():
                    return
                n = min(ft.CHUNK_BYTES, o.size - offset)
                body = self._chunk(o, offset, n, zenoh)
                if body is None:
                    return  # left for later (state and part stay)
                out.write(body)
                h.update(body)
                offset += n
                fetched += n
                if rate > 0:
                    ahead = fetched / rate - (time.monotonic() - started)
                    if ahead > 0:
                        time.sleep(ahead)
        if h.hexdigest() != o.sha256:
            log.warning("job %s: %s does not match the offer's SHA-256; fetching it again", o.job_id, o.name)
            part.unlink(missing_ok=True)
            self._enqueue(o)
            return
        # The check and the rename under the hand-out lock: a job handed out meanwhile lists
        # its inputs either before this file arrived or after, never half-way.
        with self.d._work_lock:
            if not self._current(o):
                return
            target = self.settings.job_dir(o.job_id) / o.name
            target.parent.mkdir(parents=True, exist_ok=True)
            try:
                os.replace(part, target)
            except FileNotFoundError:
                return  # forgotten meanwhile (the job was handed out again)
            state.unlink(missing_ok=True)
        log.info("job %s: %s from engine %s (%d bytes, %.2f s)", o.job_id, o.name, o.engine_id, o.size,
                 time.monotonic() - started)

    def _chunk(self, o: ft.Offer, offset: int, n: int, zenoh) -> Optional[bytes]:
        selector = ft.offer_chunk_selector(o, offset, n)
        last = "no reply"
        for attempt in range(_TRIES):
            if self._stop.is_set() or not self._current(o):
                return None
            if attempt:
                time.sleep(1.0)
            try:
                for reply in self.d.session.get(selector, timeout=10.0, priority=zenoh.Priority.BACKGROUND):
                    if reply.ok is None:
                        last = reply.err.payload.to_string() if reply.err is not None else "error"
                        if "no such offer" in last:
                            log.info("job %s: offer %d of %s is gone (%s)", o.job_id, o.seq, o.name, last)
                            return None
                        continue
                    return ft.unpack_chunk(reply.ok.payload.to_bytes(), n)
            except Exception as e:  # noqa: BLE001 - a bad chunk, or the session reconnecting
                last = str(e)
        log.warning("job %s: cannot fetch %s from engine %s at %d: %s; left for later", o.job_id, o.name,
                    o.engine_id, offset, last)
        return None

    # ------------------------------------------------------------------ finishing

    def finish_after_transfer(self, job_id: str, engine_id: str, token: str, message: str) -> None:
        """A finished run whose result is still on its worker: finished once it is here."""
        tdir = self._transfer_dir(job_id)
        tdir.mkdir(parents=True, exist_ok=True)
        (tdir / "finish.json").write_text(json.dumps({"engine_id": engine_id, "token": token, "message": message}))
        with self._cv:
            self._finishing[job_id] = (engine_id, token, message)
        self._maybe_finish(job_id)

    def finishing(self, job_id: str) -> bool:
        """Whether the job's run is done on its worker and its result is here or on its way
        (a Finished status, or a result offer being fetched)."""
        with self._cv:
            return job_id in self._finishing or any(self._inflight.get((job_id, n)) for n in ft.RESULT_FILES)

    def _maybe_finish(self, job_id: str) -> None:
        with self._cv:
            pending = self._finishing.get(job_id)
        if pending is None:
            return
        jdir = self.settings.job_dir(job_id)
        if not all((jdir / n).is_file() for n in ft.RESULT_FILES):
            return
        with self._cv:
            if self._inflight.get((job_id, CHECKPOINT)):
                # The final checkpoint, offered just before result.h5, is still on its way
                # (fetched again after a bad digest, say): finishing now would void its offer,
                # and a finished job's checkpoint is what a continuation starts from.
                return
        engine_id, token, message = pending
        if self.d.finish_transferred(job_id, engine_id, token, message):
            # As on a shared DATA: the snapshots live in result.h5 now.
            shutil.rmtree(jdir / "snapshots", ignore_errors=True)
        self.forget(job_id)

    def forget(self, job_id: str) -> None:
        """Ends every transfer of the job (handed out anew, lost, or done)."""
        with self._cv:
            self._finishing.pop(job_id, None)
            self._ended.pop(job_id, None)
            for k in [k for k in self._newest if k[0] == job_id]:
                self._newest[k] = 2 ** 63  # anything still queued is superseded
        shutil.rmtree(self._transfer_dir(job_id), ignore_errors=True)

    # ------------------------------------------------------------------ inputs (service -> worker)

    def input_files(self, job_id: str) -> list[dict]:
        """What a worker without DATA needs of this job: its packing and what a resume
        continues from (the checkpoint and the snapshots), with sizes and SHA-256."""
        jdir = self.settings.job_dir(job_id)
        names = [n for n in (ft.INPUT_FILE, CHECKPOINT) if (jdir / n).is_file()]
        if (jdir / CHECKPOINT).is_file() and (jdir / "snapshots").is_dir():
            names += sorted(f"snapshots/{p.name}" for p in (jdir / "snapshots").iterdir()
                            if ft.NAME_RE.match(f"snapshots/{p.name}"))
        out = []
        for n in names:
            p = jdir / n
            st = p.stat()
            cached = self._sha_cache.get(str(p))
            if cached is None or cached[:2] != (st.st_size, st.st_mtime_ns):
                cached = (st.st_size, st.st_mtime_ns, ft.sha256_file(p))
                self._sha_cache[str(p)] = cached
            out.append({"name": n, "size": st.st_size, "sha256": cached[2]})
        return out

    def _on_input_query(self, query) -> None:
        from frazil_proto import keys
        try:
            job_id, topic = keys.parse_job_key(str(query.key_expr))
            p = query.parameters
            engine_id, token, name = keys.check_id(p.get("engine_id") or ""), p.get("token") or "", p.get("name") or ""
            ft.check_name(name)
            offset, length = int(p.get("offset") or -1), int(p.get("length") or -1)
            if offset < 0 or not 0 < length <= ft.MAX_CHUNK_BYTES:
                raise ValueError("want offset >= 0 and 0 < length <= 4 MiB")
        except ValueError as e:
            query.reply_err(f"bad input request: {e}".encode())
            return
        why = self.d._holds(job_id, engine_id, token)
        if why is not None:
            self.d._drop(why if why != "late" else "not_running")
            query.reply_err(b"not this engine's job")
            return
        path = self.settings.job_dir(job_id) / name
        try:
            with open(path, "rb") as f:
                f.seek(offset)
                body = f.read(length)
        except OSError:
            query.reply_err(f"no {name} for this job".encode())
            return
        query.reply(query.key_expr, ft.pack_chunk(body))

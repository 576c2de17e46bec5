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

Every file from a worker is untrusted input (issue 27; docs/security.md): an offer of a
name no worker writes, or larger than its job can produce (untrusted_files.OutputBounds,
finding 5), is refused before a byte is fetched; a fetched file is checked
(untrusted_files.check_worker_file: no links, no external storage, no filters, shapes
within the job's bounds; findings 2 and 3) before it is renamed into DATA. A refusal is
counted in frazil_fabric_refused_files_total{reason} and fails the job, naming the file
and what is wrong. A fetch takes every replier's answer apart (finding 4: anyone with the
engine certificate may answer on engines/*/files): the replier whose bytes match the
offer's SHA-256 is the worker, and for the rest of that assignment only its answers count.
A finished run whose result cannot be fetched is given back to the queue (counted as a
lost attempt) after FRAZIL_TRANSFER_GIVE_UP_S seconds without it, rather than staying
running for good.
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

from . import untrusted_files
from .assignments import LATE

log = logging.getLogger("frazil.transfer")

CHECKPOINT = ft.CHECKPOINT_FILE
# Files whose arrival may complete a finished run: its result files, and its final
# checkpoint, which the worker offers just before result.h5 (a continuation starts from it).
FINISH_AFTER = (*ft.RESULT_FILES, CHECKPOINT)

# A chunk is asked for again this many times (1 s apart) before the offer is left for
# later (a worker cut off, or gone: its job is then re-queued anyway).
_TRIES = 30
# An offer whose bytes match its SHA-256 from no replier, or that no replier serves, is
# fetched again at most this many times, then given up (issue 27, finding 4).
_ATTEMPTS = 3
# Repliers whose answers to one fetch are kept apart at most (the worker, and whoever else
# answers on engines/{id}/files: issue 27, finding 4).
_MAX_REPLIERS = 8
# Rounds in which every replier says the offer is gone before the service believes it.
_GONE_ROUNDS = 3
# The fixed reasons of frazil_fabric_refused_files_total.
REFUSE_REASONS = ("not_a_worker_file", "too_large", "bad_file", "unfetchable")


def give_up_s() -> float:
    """Seconds a finished run's result may be missing, nothing of it on its way, before the
    job goes back to the queue (issue 27, finding 4). FRAZIL_TRANSFER_GIVE_UP_S, default 300."""
    try:
        return max(1.0, float(os.environ.get("FRAZIL_TRANSFER_GIVE_UP_S", "300")))
    except ValueError:
        return 300.0


def _flat(name: str) -> str:
    return name.replace("/", "__")


class FileTransfers:
    """Binds every offer and input fetch to its assignment through `assignments`
    (assignments.py); `finished(job_id, engine_id, token, message)` finishes a job whose
    result is here (StatusUpdates.finish_transferred), True if that assignment still held it."""

    def __init__(self, settings, db, assignments, metrics=None, finished=None):
        self.settings, self.db, self.assignments, self._finished = settings, db, assignments, finished
        self.session = None  # the session of the declarations (the service's, dispatch.py)
        self._cv = threading.Condition()
        self._queue: deque[ft.Offer] = deque()
        self._newest: dict[tuple[str, str], int] = {}      # (job, name) -> newest offer's seq
        self._finishing: dict[str, tuple[str, str, str]] = {}  # job -> (engine, token, message)
        self._stop = threading.Event()
        self._thread: Optional[threading.Thread] = None
        self._sha_cache: dict[str, tuple[int, int, str]] = {}  # path -> (size, mtime_ns, sha256)
        self._ended: dict[str, str] = {}  # job -> token of the interrupted assignment that gave it back
        self._inflight: dict[tuple[str, str], int] = {}  # (job, name) -> offers queued or being fetched
        # (job, token) -> the replier id whose bytes matched an offer of that assignment: the
        # worker itself; only its answers count for the assignment's later offers.
        self._repliers: dict[tuple[str, str], str] = {}
        self._attempts: dict[tuple[str, str, int], int] = {}  # (job, name, seq) -> fetches that failed
        self._abandoned: dict[str, dict[str, str]] = {}  # job -> {name: why its offer was given up}
        self._finishing_since: dict[str, float] = {}  # job -> monotonic time its Finished came
        self._bounds: dict[str, untrusted_files.OutputBounds] = {}
        self._give_up_s = give_up_s()
        self.refused = None
        if metrics is not None:
            from prometheus_client import Counter
            self.refused = Counter("frazil_fabric_refused_files",
                                   "Files from workers refused: a name no worker writes, larger than the job can "
                                   "produce, not the engine's output, or not fetchable from the worker",
                                   ["reason"], registry=metrics.registry)
            for reason in REFUSE_REASONS:
                self.refused.labels(reason)

    # ------------------------------------------------------------------ life cycle

    def declarations(self, session) -> list:
        from frazil_proto import keys
        self.session = session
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
        with self.db.read() as s:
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
                    self._finishing_since[job_id] = time.monotonic()
                except (ValueError, KeyError, OSError):
                    pass
            rep = tdir / "replier.json"
            if rep.is_file():
                try:
                    doc = json.loads(rep.read_text())
                    self._repliers[(job_id, str(doc["token"]))] = str(doc["replier"])
                except (ValueError, KeyError, OSError):
                    pass
            offers = []
            for state in tdir.glob("*.json"):
                if state.name in ("finish.json", "replier.json"):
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
            self.assignments.drop("undecodable")
            return
        if o.job_id != key_job or topic != "files":
            self.assignments.drop("bad_key")
            return
        why = self._why_not(o)
        if why is not None:
            if why != LATE:
                self.assignments.drop(why)
                self.assignments.revoke_if_stale(o.job_id, o.token)
                log.warning("dropped the offer of %s of job %s from engine %r: %s", o.name, o.job_id, o.engine_id, why)
            return
        refusal = self._refusal(o)
        if refusal is not None:
            self._refuse(o, *refusal)
            return
        tdir = self._transfer_dir(o.job_id)
        tdir.mkdir(parents=True, exist_ok=True)
        self._state(o).write_text(json.dumps(o.__dict__))
        self._enqueue(o)

    # ------------------------------------------------------------------ untrusted files (issue 27)

    def _output_bounds(self, job_id: str) -> untrusted_files.OutputBounds:
        """What the job can write (finding 5), from its row: particles, steps, and the
        document with every default (its diagnostics and snapshot intervals)."""
        b = self._bounds.get(job_id)
        if b is None:
            from sqlalchemy import select
            from .models import Job
            with self.db.read() as s:
                row = s.execute(select(Job.particles, Job.steps, Job.filled_document, Job.document)
                                .where(Job.id == job_id)).first()
            if row is None:
                return untrusted_files.OutputBounds(particles=1, rows=2, snapshots=2, document_bytes=0)
            b = untrusted_files.OutputBounds.of_job(row[0] or 1, row[1] or 1,
                                                     row[2] if isinstance(row[2], dict) else row[3])
            if len(self._bounds) > 10000:
                self._bounds.clear()
            self._bounds[job_id] = b
        return b

    def _refusal(self, o: ft.Offer) -> Optional[tuple[str, str]]:
        """(reason, message) when an offer is refused before anything of it is fetched."""
        if not untrusted_files.WORKER_FILES.match(o.name):
            return "not_a_worker_file", (f"engine {o.engine_id} offered {o.name}, which is no file a worker writes "
                                         f"(it may offer its checkpoint, result.h5, result.xdmf and snapshots)")
        most = self._output_bounds(o.job_id).file_bytes(o.name)
        if o.size > most:
            return "too_large", (f"engine {o.engine_id} offered {o.name} of {o.size} bytes, more than this job can "
                                 f"produce ({most} bytes: twice what its particles, steps, diagnostics and snapshot "
                                 f"intervals make, plus 1 MiB; docs/security.md)")
        return None

    def _refuse(self, o: ft.Offer, reason: str, message: str) -> None:
        """Counts a refused file, drops what was fetched of it, and fails the job if that
        assignment still holds it (a worker whose files are not the engine's output has
        nothing the job can use; the Cancel stops its run)."""
        if self.refused is not None:
            self.refused.labels(reason).inc()
        log.warning("job %s: refused %s from engine %s: %s", o.job_id, o.name, o.engine_id, message)
        self._part(o).unlink(missing_ok=True)
        self._state(o).unlink(missing_ok=True)
        from . import queue as q
        from .models import Job
        control = None
        with self.db.write() as s:
            job = s.get(Job, o.job_id)
            if self.assignments.mismatch(job, o.engine_id, o.token) is not None:
                return
            q.transition(job, q.FAILED, message=f"refused a file from the worker: {message}")
            control = job.control_token
        self.assignments.ended(o.job_id)
        self.forget(o.job_id)
        try:
            self.assignments.cancel(o.job_id, reason="a file of this run was refused by the service",
                                    control_token=control)
        except Exception as e:  # noqa: BLE001 - the session may be closing
            log.debug("cancel of %s: %s", o.job_id, e)

    def _trusted(self, o: ft.Offer) -> Optional[str]:
        with self._cv:
            return self._repliers.get((o.job_id, o.token))

    def _trust(self, o: ft.Offer, replier: str) -> None:
        with self._cv:
            self._repliers[(o.job_id, o.token)] = replier
            if len(self._repliers) > 10000:
                self._repliers.pop(next(iter(self._repliers)))
        try:
            (self._transfer_dir(o.job_id) / "replier.json").write_text(json.dumps({"token": o.token,
                                                                                  "replier": replier}))
        except OSError:
            pass

    def _failed(self, o: ft.Offer, why: str) -> None:
        """A fetch of the offer failed: fetched again up to _ATTEMPTS times, then given up."""
        k = (o.job_id, o.name, o.seq)
        with self._cv:
            self._attempts[k] = n = self._attempts.get(k, 0) + 1
        if n < _ATTEMPTS:
            log.warning("job %s: %s (attempt %d of %d); fetching it again", o.job_id, why, n, _ATTEMPTS)
            self._enqueue(o)
            return
        self._abandon(o, why)

    def _abandon(self, o: ft.Offer, why: str) -> None:
        if self.refused is not None:
            self.refused.labels("unfetchable").inc()
        log.warning("job %s: gave up %s (offer %d) from engine %s: %s", o.job_id, o.name, o.seq, o.engine_id, why)
        self._part(o).unlink(missing_ok=True)
        self._state(o).unlink(missing_ok=True)
        with self._cv:
            self._attempts.pop((o.job_id, o.name, o.seq), None)
            if o.name in ft.RESULT_FILES:
                self._abandoned.setdefault(o.job_id, {})[o.name] = why

    def _check_stuck(self) -> None:
        """Finished runs whose result is not here and not on its way (given up, or never
        offered) go back to the queue after give_up_s (issue 27, finding 4)."""
        now = time.monotonic()
        with self._cv:
            jobs = [(j, self._finishing_since.get(j, now)) for j in self._finishing]
        for job_id, since in jobs:
            jdir = self.settings.job_dir(job_id)
            missing = [n for n in ft.RESULT_FILES if not (jdir / n).is_file()]
            with self._cv:
                busy = any(self._inflight.get((job_id, n)) for n in FINISH_AFTER)
                given_up = {n: w for n, w in self._abandoned.get(job_id, {}).items() if n in missing}
            if not missing or busy or now - since < self._give_up_s:
                continue
            why = "; ".join(f"{n}: {w}" for n, w in given_up.items()) or "never offered"
            self._give_up(job_id, f"{', '.join(missing)} not fetched in {self._give_up_s:.0f} s ({why})")

    def _give_up(self, job_id: str, why: str) -> None:
        from . import queue as q
        from .models import Job
        with self._cv:
            pending = self._finishing.get(job_id)
        if pending is None:
            return
        engine_id, token, _ = pending
        with self.db.write() as s:
            job = s.get(Job, job_id)
            if self.assignments.mismatch(job, engine_id, token) is None:
                self.assignments.revoke(job)
                new = q.requeue(job, counted=True, reason=f"its result could not be fetched from engine {engine_id}: "
                                f"{why}", max_attempts=self.settings.max_attempts)
                log.warning("job %s: result of engine %s not fetched (%s) -> %s", job_id, engine_id, why, new)
        self.assignments.ended(job_id)
        self.forget(job_id)

    def _enqueue(self, o: ft.Offer) -> None:
        with self._cv:
            k = (o.job_id, o.name)
            if o.seq >= self._newest.get(k, -1):
                self._newest[k] = o.seq
            self._queue.append(o)
            self._inflight[k] = self._inflight.get(k, 0) + 1
            self._abandoned.get(o.job_id, {}).pop(o.name, None)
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
        checked = time.monotonic()
        while not self._stop.is_set():
            with self._cv:
                while not self._queue and not self._stop.is_set():
                    self._cv.wait(1.0)
                    if time.monotonic() - checked >= 1.0:
                        break
                if self._stop.is_set():
                    return
                if not self._queue:
                    o = None
                else:
                    o = self._queue.popleft()
                    superseded = self._newest.get((o.job_id, o.name), -1) > o.seq
            if time.monotonic() - checked >= 1.0:
                checked = time.monotonic()
                try:
                    self._check_stuck()
                except Exception:  # noqa: BLE001
                    log.exception("checking finished runs whose result is missing")
            if o is None:
                continue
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
        why = self.assignments.holds(o.job_id, o.engine_id, o.token)
        if why == "not_running":
            with self._cv:
                if self._ended.get(o.job_id) == o.token:
                    return None
        return why

    def _current(self, o: ft.Offer) -> bool:
        return self._why_not(o) is None

    def _fetch(self, o: ft.Offer) -> None:
        """Fetches the offer chunk by chunk. Each replier's answers are kept apart (issue 27,
        finding 4: anyone with the engine certificate may answer on engines/{id}/files);
        the one whose bytes match the offer's SHA-256 wins, and is then the only replier
        heard for the assignment's later offers (whose fetch resumes where it stopped)."""
        import zenoh
        state = self._state(o)
        part = self._part(o)
        if not self._current(o):
            return
        self._drop_older(o)
        trusted = self._trusted(o)
        cand_dir = self._transfer_dir(o.job_id) / "candidates" / f"{_flat(o.name)}.{o.seq}"
        shutil.rmtree(cand_dir, ignore_errors=True)
        # replier id -> [path, file, hash]
        candidates: dict[str, list] = {}
        offset = 0
        if trusted is not None:
            # What a previous attempt (or service process) fetched of this very offer stays.
            have = part.stat().st_size if part.exists() else 0
            if have > o.size:
                part.unlink()
                have = 0
            candidates[trusted] = [part, open(part, "ab"), ft.hash_file(part) if have else hashlib.sha256()]
            offset = have
        else:
            part.unlink(missing_ok=True)  # whose bytes these were is not known: start anew
        rate = self.settings.transfer_rate
        started, fetched = time.monotonic(), 0
        try:
            if o.size == 0:  # nothing to ask anyone for: the offer's digest says whether it is empty
                part.write_bytes(b"")
                candidates.setdefault(trusted or "", [part, open(part, "ab"), hashlib.sha256()])
            while offset < o.size:
                if self._stop.is_set():
                    return
                n = min(ft.CHUNK_BYTES, o.size - offset)
                bodies = self._chunk(o, offset, n, zenoh, trusted, set(candidates) if offset else None)
                if bodies is None:
                    return  # no longer wanted, or given up (_chunk says which)
                for rid in list(candidates):
                    if rid not in bodies:  # a replier that skipped a chunk has no whole file
                        c = candidates.pop(rid)
                        c[1].close()
                        c[0].unlink(missing_ok=True)
                for rid, body in bodies.items():
                    if rid not in candidates:
                        if offset or len(candidates) >= _MAX_REPLIERS:
                            continue
                        cand_dir.mkdir(parents=True, exist_ok=True)
                        path = cand_dir / f"{len(candidates)}.part"
                        candidates[rid] = [path, open(path, "wb"), hashlib.sha256()]
                    candidates[rid][1].write(body)
                    candidates[rid][2].update(body)
                offset += n
                fetched += n
                if rate > 0:
                    ahead = fetched / rate - (time.monotonic() - started)
                    if ahead > 0:
                        time.sleep(ahead)
            for c in candidates.values():
                c[1].close()
            winner = next((rid for rid, c in candidates.items() if c[2].hexdigest() == o.sha256), None)
            if winner is None:
                part.unlink(missing_ok=True)
                self._failed(o, f"{o.name} from {len(candidates)} replier(s) matches the offer's SHA-256 from none")
                return
            if candidates[winner][0] != part:
                os.replace(candidates[winner][0], part)
            if trusted is None and winner:
                self._trust(o, winner)
                if len(candidates) > 1:
                    log.warning("job %s: %d repliers answered for %s of engine %s; the one whose bytes match the "
                                "offer's SHA-256 is kept", o.job_id, len(candidates), o.name, o.engine_id)
        finally:
            for c in candidates.values():
                c[1].close()
            shutil.rmtree(cand_dir, ignore_errors=True)
        # The file as it arrived, before DATA has it: the engine's output, within what the
        # job can produce (issue 27, findings 2, 3 and 5).
        try:
            untrusted_files.check_worker_file(part, o.name, self._output_bounds(o.job_id))
        except (untrusted_files.UntrustedFileError, OSError) as e:
            self._refuse(o, "bad_file", f"engine {o.engine_id}'s {o.name} is not the engine's output: {e}")
            return
        # The check and the rename under the hand-out lock: a job handed out meanwhile lists
        # its inputs either before this file arrived or after, never half-way.
        with self.assignments.hand_out_lock:
            if not self._current(o):
                return
            target = self.settings.job_dir(o.job_id) / o.name
            target.parent.mkdir(parents=True, exist_ok=True)
            try:
                os.replace(part, target)
            except FileNotFoundError:
                return  # forgotten meanwhile (the job was handed out again)
            state.unlink(missing_ok=True)
        with self._cv:
            self._attempts.pop((o.job_id, o.name, o.seq), None)
        log.info("job %s: %s from engine %s (%d bytes, %.2f s)", o.job_id, o.name, o.engine_id, o.size,
                 time.monotonic() - started)

    def _chunk(self, o: ft.Offer, offset: int, n: int, zenoh, trusted: Optional[str],
               wanted: Optional[set]) -> Optional[dict[str, bytes]]:
        """{replier id: chunk} of the repliers that answered with a well-formed chunk: only
        `trusted` once it is known, else every replier (`wanted`: those still in the race,
        None at the first chunk). None when the offer is no longer wanted, or gone: then
        _failed or _abandon has taken care of it."""
        selector = ft.offer_chunk_selector(o, offset, n)
        last, gone_rounds = "no reply", 0
        for attempt in range(_TRIES):
            if self._stop.is_set() or not self._current(o):
                return None
            with self._cv:
                if self._newest.get((o.job_id, o.name), -1) > o.seq:
                    return None  # superseded by a newer offer of the file
            if attempt:
                time.sleep(1.0)
            bodies: dict[str, bytes] = {}
            errors: dict[str, str] = {}
            try:
                # Every replier's answer (no consolidation, which would keep one of them).
                for reply in self.session.get(selector, timeout=10.0, priority=zenoh.Priority.BACKGROUND,
                                                target=zenoh.QueryTarget.ALL,
                                                consolidation=zenoh.ConsolidationMode.NONE):
                    rid = str(reply.replier_id) if reply.replier_id is not None else ""
                    if trusted is not None and rid != trusted:
                        continue
                    if reply.ok is None:
                        errors[rid] = reply.err.payload.to_string() if reply.err is not None else "error"
                    else:
                        try:
                            bodies[rid] = ft.unpack_chunk(reply.ok.payload.to_bytes(), n)
                        except ValueError as e:  # one replier's bad chunk: the others' still count
                            errors[rid] = str(e)
                    if trusted is not None:
                        break  # the worker answered; nobody else is heard
            except Exception as e:  # noqa: BLE001 - the session reconnecting
                last = str(e)
                continue
            if wanted is not None:
                bodies = {rid: b for rid, b in bodies.items() if rid in wanted}
            if bodies:
                return bodies
            if errors:
                last = "; ".join(sorted(set(errors.values())))[:300]
            # "no such offer" decides only when the worker itself says so, or when every
            # replier says so round after round (a worker restarted, the offer dropped).
            if errors and all("no such offer" in e for e in errors.values()):
                gone_rounds += 1
                if trusted is not None or gone_rounds >= _GONE_ROUNDS:
                    log.info("job %s: offer %d of %s is gone (%s)", o.job_id, o.seq, o.name, last)
                    self._abandon(o, f"the worker no longer has it ({last})")
                    return None
        self._failed(o, f"cannot fetch {o.name} from engine {o.engine_id} at {offset}: {last}")
        return None

    # ------------------------------------------------------------------ finishing

    def finish_after_transfer(self, job_id: str, engine_id: str, token: str, message: str) -> None:
        """A finished run whose result is still on its worker: finished once it is here."""
        tdir = self._transfer_dir(job_id)
        tdir.mkdir(parents=True, exist_ok=True)
        (tdir / "finish.json").write_text(json.dumps({"engine_id": engine_id, "token": token, "message": message}))
        with self._cv:
            self._finishing[job_id] = (engine_id, token, message)
            self._finishing_since.setdefault(job_id, time.monotonic())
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
        if self._finished(job_id, engine_id, token, message):
            # As on a shared DATA: the snapshots live in result.h5 now.
            shutil.rmtree(jdir / "snapshots", ignore_errors=True)
        self.forget(job_id)

    def forget(self, job_id: str) -> None:
        """Ends every transfer of the job (handed out anew, lost, or done)."""
        with self._cv:
            self._finishing.pop(job_id, None)
            self._finishing_since.pop(job_id, None)
            self._abandoned.pop(job_id, None)
            self._bounds.pop(job_id, None)
            for k in [k for k in self._repliers if k[0] == job_id]:
                del self._repliers[k]
            for k in [k for k in self._attempts if k[0] == job_id]:
                del self._attempts[k]
            self._ended.pop(job_id, None)
            # What is still queued is dropped, and the newest seqs are forgotten: a new
            # assignment's offers (a worker's seqs start anew) are never taken for stale ones.
            dropped = [x for x in self._queue if x.job_id == job_id]
            if dropped:
                self._queue = deque(x for x in self._queue if x.job_id != job_id)
                for x in dropped:
                    k = (x.job_id, x.name)
                    self._inflight[k] -= 1
                    if not self._inflight[k]:
                        del self._inflight[k]
            for k in [k for k in self._newest if k[0] == job_id]:
                del self._newest[k]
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
        why = self.assignments.holds(job_id, engine_id, token)
        if why is not None:
            self.assignments.drop(why if why != LATE else "not_running")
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

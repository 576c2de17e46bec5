"""The typed Python API of the Frazil service.

The response models are the REST contract's (`frazil_api`, which the service answers with):
one definition, so the client cannot drift from what the service sends, and no import of the
service (issue 30). Every error the service answers
(RFC 9457 problem details) becomes a `FrazilError` that names the field at fault and says
what to do.
"""
from __future__ import annotations

import json
import os
import pathlib
import tempfile
import time
from typing import TYPE_CHECKING, Any, Callable, Iterable, Iterator, Mapping, Optional, Sequence, Union

import httpx
from frazil_api import (STUDY_TERMINAL, TERMINAL, ImpactsOut, JobDetail, JobPage, Me, PackingOut, Preset, SeriesOut,
                        StudyDetail, StudyMember, StudyPage, StudySummary)

from .config import ConfigError, Settings, config_path, load_settings
from .errors import FrazilError, StreamRefused
from .live import LiveView, SSEDecoder, ViewerError, open_sink

if TYPE_CHECKING:  # heavy imports only where used
    import h5py
    import pandas
    import xarray

__all__ = ["Client", "Job", "Study", "FrazilError", "JobFailed", "StreamRefused", "LiveView", "TERMINAL",
           "STUDY_TERMINAL", "branch_document"]

# TERMINAL and STUDY_TERMINAL (frazil_api): job states are proto's (common.fbs JobState); a
# study also ends finished_partly or empty.
USER_AGENT = "frazil-client/0.1.0"
JobInput = Union[Mapping[str, Any], str, os.PathLike]


# Answers that refuse an event stream, where polling still works (issue 28).
STREAM_REFUSED = (404, 405, 429, 501)
# A stream that breaks off is opened again this many times in a row before giving up.
STREAM_RETRIES = 5


class JobFailed(FrazilError):
    """A waited-for job ended failed or cancelled; `.job` is its last state."""

    def __init__(self, job: "Job"):
        info = job.info
        super().__init__(f"job {info.id} {info.state.value}" + (f": {info.message}" if info.message else ""),
                         status=0)
        self.job = job


def _problem_message(r: httpx.Response) -> tuple[str, Optional[str], dict]:
    """(message, field, body) of an error answer: problem details, or any older shape."""
    try:
        body = r.json()
    except ValueError:
        text = r.text.strip()
        return (text[:500] or r.reason_phrase or f"HTTP {r.status_code}"), None, {}
    if not isinstance(body, dict):
        return str(body)[:500], None, {}
    field = body.get("field")
    detail = body.get("detail")
    if isinstance(detail, list) and detail:  # FastAPI's own validation shape
        first = detail[0] if isinstance(detail[0], dict) else {"msg": str(detail[0])}
        field = field or first.get("field") or ".".join(str(p) for p in first.get("loc", ())[1:])
        detail = first.get("msg")
    msg = str(detail or body.get("title") or f"HTTP {r.status_code}")
    if field and field not in msg:
        msg = f"{field}: {msg}"
    return msg, field, body


class Client:
    """A connection to one Frazil service.

    `url` and `token` default to `FRAZIL_URL` and `FRAZIL_TOKEN`, then to the config file
    (`frazil_client.config`), then to `http://127.0.0.1:8000` without a token."""

    def __init__(self, url: Optional[str] = None, token: Optional[str] = None, *, timeout: float = 30.0,
                 settings: Optional[Settings] = None):
        try:
            self.settings = settings or load_settings(url, token)
        except ConfigError as e:
            raise FrazilError(str(e)) from None
        headers = {"User-Agent": USER_AGENT, "Accept": "application/json, application/problem+json"}
        if self.settings.token:
            headers["Authorization"] = f"Bearer {self.settings.token}"
        self.url = self.settings.url
        self._http = httpx.Client(base_url=self.url, headers=headers, timeout=timeout)

    # ------------------------------------------------------------------ plumbing
    def close(self) -> None:
        self._http.close()

    def __enter__(self) -> "Client":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _hint(self, status: int) -> Optional[str]:
        where = f"FRAZIL_TOKEN, or token in {config_path()}"
        if status == 401:
            if self.settings.token:
                return (f"the service does not know this token: set the right one in {where} "
                        f"(an admin prints a new one with `frazil-service users token NAME`)")
            return (f"this service wants a token: set {where} "
                    f"(an admin makes one with `frazil-service users add NAME`)")
        if status == 404:
            return "`frazil list` shows your jobs and studies"
        if status == 413:
            return "the request is larger than the service's max_request_bytes"
        if status == 429:
            return "wait for some of your jobs to finish, or cancel some (`frazil list`, `frazil cancel ID`)"
        if status == 503:
            return "the service cannot do this now; try again later, or ask its operator"
        return None

    def request(self, method: str, path: str, *, expect: Sequence[int] = (200,), **kw) -> httpx.Response:
        try:
            r = self._http.request(method, path, **kw)
        except httpx.TransportError as e:
            raise self._unreachable(e) from None
        if r.status_code not in expect:
            raise self._error(r)
        return r

    def _error(self, r: httpx.Response, cls: type = FrazilError) -> FrazilError:
        msg, field, body = _problem_message(r)
        return cls(msg, status=r.status_code, field=field, hint=self._hint(r.status_code), problem=body)

    def _unreachable(self, e: Exception, what: str = "") -> FrazilError:
        return FrazilError(
            f"cannot reach the Frazil service at {self.url}{what} ({type(e).__name__}: {e})",
            hint=f"is it running (`frazil-service serve`)? The URL comes from {self.settings.source}; "
                 f"set FRAZIL_URL or url in {config_path()}")

    def _json(self, method: str, path: str, **kw) -> Any:
        return self.request(method, path, **kw).json()

    def download(self, path: str, dest: Union[str, os.PathLike]) -> pathlib.Path:
        """Streams `path` into `dest` (written under a temporary name, then renamed)."""
        dest = pathlib.Path(dest)
        dest.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{dest.name}.", dir=dest.parent)
        try:
            with os.fdopen(fd, "wb") as f:
                try:
                    with self._http.stream("GET", path, timeout=httpx.Timeout(30.0, read=None)) as r:
                        if r.status_code != 200:
                            r.read()
                            msg, field, body = _problem_message(r)
                            raise FrazilError(msg, status=r.status_code, field=field, hint=self._hint(r.status_code),
                                              problem=body)
                        for chunk in r.iter_bytes(1 << 20):
                            f.write(chunk)
                except httpx.TransportError as e:
                    raise FrazilError(f"download of {path} from {self.url} broke off ({e})",
                                      hint="try again; a download always starts over") from None
            os.replace(tmp, dest)
        except BaseException:
            if os.path.exists(tmp):
                os.unlink(tmp)
            raise
        return dest

    # ------------------------------------------------------------------ live streams (issue 28)
    def events(self, path: str, last_event_id: Optional[str] = None, timeout: Optional[float] = None,
               heartbeats: bool = False) -> Iterator[Optional[dict]]:
        """The Server-Sent Events of `path` (a job's or a study's `/events`), parsed: dicts
        {"event", "id", "data"}, until the `end` event (yielded last). A connection that breaks
        off, or closes before `end`, is opened again with `Last-Event-ID`: the service sends
        what came after that event, so nothing repeats and nothing is lost. With `heartbeats`,
        the service's keep-alive comments come through as None. Raises StreamRefused where the
        service does not offer the stream, TimeoutError after `timeout` seconds."""
        deadline = None if timeout is None else time.monotonic() + timeout
        last, failures, delay, connected = last_event_id, 0, 0.5, False

        def left() -> Optional[float]:
            if deadline is None:
                return None
            rest = deadline - time.monotonic()
            if rest <= 0:
                raise TimeoutError(f"{path}: no end after {timeout} s")
            return rest

        while True:
            headers = {"Accept": "text/event-stream", "Cache-Control": "no-cache"}
            if last is not None:
                headers["Last-Event-ID"] = last
            rest = left()
            # The service sends a heartbeat while idle; a minute of silence is a dead connection.
            read = 60.0 if rest is None else max(0.05, min(60.0, rest))
            got = False
            try:
                with self._http.stream("GET", path, headers=headers, timeout=httpx.Timeout(30.0, read=read)) as r:
                    if r.status_code != 200:
                        r.read()
                        raise self._error(r, StreamRefused if r.status_code in STREAM_REFUSED else FrazilError)
                    if not r.headers.get("content-type", "").startswith("text/event-stream"):
                        raise StreamRefused(f"{path} answers {r.headers.get('content-type')!r}, not an event stream",
                                            status=r.status_code)
                    connected = True
                    dec = SSEDecoder(last)
                    for chunk in r.iter_bytes():
                        for item in dec.feed(chunk):
                            if item is None:
                                if heartbeats:
                                    yield None
                            else:
                                got, failures = True, 0
                                last = item["id"] if item["id"] is not None else last
                                yield item
                                if item["event"] == "end":
                                    return
                            left()
                    if dec.retry_ms is not None:
                        delay = dec.retry_ms / 1000.0
            except httpx.TransportError as e:
                if not connected:
                    raise StreamRefused(f"no event stream at {self.url}{path} ({type(e).__name__}: {e})") from None
                if isinstance(e, httpx.TimeoutException):
                    left()
            if not got:
                failures += 1
                if failures > STREAM_RETRIES:
                    raise FrazilError(f"the event stream {path} broke off {failures} times in a row",
                                      hint="is the service restarting? `frazil watch ID` follows it again")
            rest = left()
            time.sleep(delay if rest is None else min(delay, rest))

    def follow(self, path: str, resume: bool = False, final: Optional[Callable[[], bool]] = None) -> "Follow":
        """The live stream of a recording (`path` with `?follow=true`), connected now: an error
        answer raises here. Iterate it for the bytes; see Follow."""
        return Follow(self, path, resume=resume, final=final)

    def view(self, path: str, what: str, *, resume: bool = False, final: Optional[Callable[[], bool]] = None,
             viewer: Union[str, Sequence[str], None] = None, notebook: Optional[bool] = None) -> LiveView:
        stream = self.follow(path, resume=resume, final=final)  # refused before a viewer opens
        try:
            sink = open_sink(viewer, notebook)
        except ViewerError as e:
            stream.close()
            raise FrazilError(str(e)) from None
        except BaseException:
            stream.close()
            raise
        return LiveView(stream, sink, what)

    # ------------------------------------------------------------------ jobs
    def submit(self, job: JobInput, priority: int = 0) -> "Job":
        """Submits one job document (a dict, or the path of a JSON file); returns its Job."""
        doc = load_document(job)
        r = self.request("POST", "/v1/jobs", json={"job": doc, "priority": priority}, expect=(201,))
        return Job(self, JobDetail.model_validate_json(r.content), etag=r.headers.get("etag"))

    def job(self, job_id: str) -> "Job":
        j = Job(self, None, job_id=job_id)
        j.refresh()
        return j

    def jobs(self, state: Optional[Iterable[str]] = None, study: Optional[str] = None, limit: int = 50,
             offset: int = 0) -> JobPage:
        params: dict[str, Any] = {"limit": limit, "offset": offset}
        if state:
            params["state"] = list(state)
        if study:
            params["study"] = study
        return JobPage.model_validate(self._json("GET", "/v1/jobs", params=params))

    # ------------------------------------------------------------------ studies
    def study(self, preset: Optional[str] = None, size: Optional[str] = None, *,
              base: Optional[JobInput] = None, axes: Union[Mapping[str, Sequence], Sequence[Mapping], None] = None,
              name: Optional[str] = None, priority: int = 0) -> "Study":
        """Creates a study: a preset (`study("paper", "reduced")`), or a base job swept over
        axes (`study(base=doc, axes={"material.friction": [0, 0.1, 0.3]})`, first axis
        outermost). Returns the Study with its members."""
        body: dict[str, Any] = {"priority": priority}
        if name is not None:
            body["name"] = name
        if preset is not None:
            body["preset"] = preset
            if size is not None:
                body["size"] = size
        if base is not None:
            body["base"] = load_document(base)
        if axes is not None:
            body["axes"] = ([{"field": k, "values": list(v)} for k, v in axes.items()] if isinstance(axes, Mapping)
                            else [dict(a) for a in axes])
        if preset is None and size is not None:
            body["size"] = size  # the service says that size needs a preset
        r = self.request("POST", "/v1/studies", json=body, expect=(201,))
        return Study(self, StudyDetail.model_validate_json(r.content))

    def get_study(self, study_id: str) -> "Study":
        return Study(self, StudyDetail.model_validate(self._json("GET", f"/v1/studies/{study_id}")))

    def studies(self, limit: int = 50, offset: int = 0) -> StudyPage:
        return StudyPage.model_validate(self._json("GET", "/v1/studies", params={"limit": limit, "offset": offset}))

    def presets(self) -> list[Preset]:
        return [Preset.model_validate(p) for p in self._json("GET", "/v1/studies/presets")]

    # ------------------------------------------------------------------ packings
    def upload_packing(self, path: Union[str, os.PathLike], name: Optional[str] = None) -> PackingOut:
        """Uploads an HDF5 packing (datasets `positions` N x 3, optional `radii` N and
        `velocities` N x 3; touching particles allowed up to the engine's overlap bound).
        `name` defaults to the file's stem. A job names it by id:
        `{"insertion": {"kind": "hdf5", "packing": p.id}, "domain": {...}}`."""
        path = pathlib.Path(path)
        try:
            f = open(path, "rb")
        except OSError as e:
            raise FrazilError(f"cannot read the packing file {path}: {e.strerror}",
                              hint="give the path of an HDF5 file with a 'positions' dataset (N x 3, m)") from None
        with f:
            r = self.request("POST", "/v1/packings", params={"name": name if name is not None else path.stem},
                             content=f, headers={"Content-Type": "application/octet-stream"}, expect=(201,),
                             timeout=httpx.Timeout(30.0, write=None, read=300.0))
        return PackingOut.model_validate_json(r.content)

    def packings(self) -> list[PackingOut]:
        """Your packings."""
        return [PackingOut.model_validate(p) for p in self._json("GET", "/v1/packings")]

    def packing(self, packing_id: str) -> PackingOut:
        return PackingOut.model_validate(self._json("GET", f"/v1/packings/{packing_id}"))

    def delete_packing(self, packing_id: str) -> None:
        """Deletes one of your packings (jobs made from it keep their copy)."""
        self.request("DELETE", f"/v1/packings/{packing_id}", expect=(204,))

    def me(self) -> Me:
        return Me.model_validate(self._json("GET", "/v1/me"))

    def get(self, any_id: str) -> Union["Job", "Study"]:
        """A job or a study, by id (study ids are `st-…` without a member suffix)."""
        return self.get_study(any_id) if is_study_id(any_id) else self.job(any_id)


def is_study_id(any_id: str) -> bool:
    return any_id.startswith("st-") and "." not in any_id


def load_document(job: JobInput) -> dict:
    if isinstance(job, Mapping):
        return dict(job)
    path = pathlib.Path(job)
    try:
        text = sys_stdin_text() if str(job) == "-" else path.read_text()
    except OSError as e:
        raise FrazilError(f"cannot read the job file {path}: {e.strerror}",
                          hint="give the path of a JSON job document (proto/examples/valid/ has some)") from None
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as e:
        raise FrazilError(f"{path} is not JSON: line {e.lineno}, column {e.colno}: {e.msg}",
                          hint="a job document is one JSON object (docs/job-reference.md)") from None
    if not isinstance(doc, dict):
        raise FrazilError(f"{path} holds a JSON {type(doc).__name__}, not a job document (a JSON object)")
    return doc


def branch_document(parent: str, patch: Optional[JobInput] = None, at: Optional[float] = None) -> dict:
    """The job document of a branch of job `parent`: the merge patch (RFC 7396) `patch`
    (a dict or a JSON file) with `insertion` set to start from the parent's state, at its
    end or at snapshot time `at` (s). The service applies the patch to the parent's whole
    (filled) document; the insertion is the parent's particles, so the patch may not set one."""
    doc = load_document(patch) if patch is not None else {}
    if "insertion" in doc:
        raise FrazilError("a branch's patch cannot set insertion: the branch starts from the parent's particles",
                          field="insertion",
                          hint="leave insertion out of the patch (with --at / at= for a snapshot time), or submit a "
                               "new job with `frazil submit` for other particles")
    if at is not None:
        if isinstance(at, bool) or not isinstance(at, (int, float)) or not at >= 0:
            raise FrazilError(f"at must be a time in seconds >= 0, not {at!r}", field="insertion.at",
                              hint="a snapshot time of the parent (its result.h5 lists them under /snapshots)")
    doc["insertion"] = {"kind": "hdf5", "from_job": parent, **({} if at is None else {"at": at})}
    return doc


def member_list(members: Any) -> list[dict]:
    """[{"label": ..., "job": {...}}] from a mapping label -> document, pairs
    (label, document), or dicts with "label" and "job"."""
    if isinstance(members, Mapping):
        items = [{"label": str(k), "job": load_document(v)} for k, v in members.items()]
    else:
        items = []
        for m in members:
            if isinstance(m, Mapping):
                if "job" not in m:
                    raise FrazilError(f"a member is {{\"label\": ..., \"job\": {{...}}}}, not {dict(m)!r}",
                                      field="members", hint="or pass a mapping label -> job document")
                items.append({**({"label": str(m["label"])} if m.get("label") is not None else {}),
                              "job": load_document(m["job"])})
            else:
                label, doc = m
                items.append({"label": str(label), "job": load_document(doc)})
    if not items:
        raise FrazilError("no members to add", field="members", hint="give at least one label and job document")
    return items


def sys_stdin_text() -> str:
    import sys
    return sys.stdin.read()


def _cache_dir() -> pathlib.Path:
    base = os.environ.get("XDG_CACHE_HOME") or str(pathlib.Path.home() / ".cache")
    return pathlib.Path(base) / "frazil"


def _frame(series: SeriesOut) -> "pandas.DataFrame":
    import numpy as np
    import pandas as pd
    data = {k: np.array([np.nan if x is None else x for x in v], dtype=float) for k, v in series.series.items()}
    df = pd.DataFrame(data)
    if "step" in df:
        df["step"] = df["step"].astype("int64")
    if "time" in df:
        df = df.set_index("time")
    df.attrs["source"] = series.source
    df.attrs["job_id"] = series.job_id
    return df


class Follow:
    """The bytes of a recording's live stream (`GET path?follow=true`) as the service commits
    them, until the recording is final; `close()` (from any thread) ends it at once.

    A job's stream is its final recording.rrd byte for byte, so with `resume` a connection
    that breaks off is opened again and the bytes already had are skipped (`Range` does not go
    with follow); a clean end before the recording is final (the service's idle limit, or an
    older service that sends what is there and stops) reads on the same way, after `final()`
    says it is not final. A study's stream interleaves its members as their bytes come, so it
    cannot resume."""

    def __init__(self, client: Client, path: str, resume: bool = False, final: Optional[Callable[[], bool]] = None):
        self.client, self.path, self.resume, self._final = client, path, resume, final
        self.bytes = 0
        self._closed = False
        self._resp: Optional[httpx.Response] = None
        self._resp = self._connect()

    def _connect(self) -> httpx.Response:
        http = self.client._http
        req = http.build_request("GET", self.path, params={"follow": "true"},
                                 timeout=httpx.Timeout(30.0, read=None))  # a queued job may be silent for long
        try:
            r = http.send(req, stream=True)
        except httpx.TransportError as e:
            raise self.client._unreachable(e, f" for {self.path}") from None
        if r.status_code != 200:
            r.read()
            r.close()
            raise self.client._error(r)
        self.following = r.headers.get("x-frazil-follow") == "true"
        return r

    def __iter__(self) -> Iterator[bytes]:
        failures = 0
        while not self._closed:
            r, skip = self._resp, self.bytes
            try:
                if r is None:
                    r = self._resp = self._connect()
                try:
                    for chunk in r.iter_bytes():
                        if skip:
                            if len(chunk) <= skip:
                                skip -= len(chunk)
                                continue
                            chunk, skip = chunk[skip:], 0
                        self.bytes += len(chunk)
                        failures = 0
                        yield chunk
                finally:
                    r.close()
                if not self.resume or self._closed or self._final is None or self._final():
                    return
            except httpx.TransportError as e:
                if self._closed:
                    return
                failures += 1
                if not self.resume or failures > STREAM_RETRIES:
                    raise FrazilError(f"the live stream {self.path} broke off after {self.bytes} bytes ({e})",
                                      hint="open it again (`frazil view ID`); the recording itself is complete "
                                           "on the service") from None
            finally:
                self._resp = None
            time.sleep(min(0.5 * 2 ** failures, 5.0))

    def close(self) -> None:
        self._closed = True
        r = self._resp
        if r is not None:
            try:
                r.close()
            except Exception:  # closing a response another thread reads: it ends that read, as meant
                pass


class Job:
    """One job of the service. `info` is the service's JobDetail as last read."""

    def __init__(self, client: Client, info: Optional[JobDetail], job_id: Optional[str] = None,
                 etag: Optional[str] = None):
        self.client = client
        self.info = info
        self.id = info.id if info is not None else job_id
        self._etag = etag

    def __repr__(self) -> str:
        if self.info is None:
            return f"Job({self.id!r})"
        return f"Job({self.id!r}, state={self.info.state.value!r}, progress={self.info.progress:.2f})"

    @property
    def state(self) -> str:
        return self.info.state.value

    @property
    def done(self) -> bool:
        return self.state in TERMINAL

    def refresh(self) -> JobDetail:
        """Reads the job again; an unchanged job costs the service a 304 (ETag)."""
        headers = {"If-None-Match": self._etag} if self._etag and self.info is not None else {}
        r = self.client.request("GET", f"/v1/jobs/{self.id}", headers=headers, expect=(200, 304))
        if r.status_code == 200:
            self.info = JobDetail.model_validate_json(r.content)
            self._etag = r.headers.get("etag")
        return self.info

    def wait(self, progress: bool = False, timeout: Optional[float] = None, poll: float = 1.0,
             check: bool = True) -> "Job":
        """Waits until the job has ended, with a progress bar (rich) if `progress`. Follows the
        job's events; only where the service refuses them does it read the job every `poll`
        seconds. Raises JobFailed if it ended failed or cancelled (unless `check` is False),
        TimeoutError after `timeout` seconds."""
        from .progress import watch
        watch([self], progress=progress, timeout=timeout, poll=poll)
        if check and self.state != "finished":
            raise JobFailed(self)
        return self

    def events(self, last_event_id: Optional[str] = None, timeout: Optional[float] = None) -> Iterator[dict]:
        """The job's events as they happen (Server-Sent Events, parsed): dicts {"event", "id",
        "data"} with event `state` (every state change, the history first), `progress`
        (progress, eta_s), `summary` (each statistics row), and `end` last. Reconnects with
        Last-Event-ID after a dropped connection; `last_event_id` starts after that event.
        Raises StreamRefused where the service offers no event stream."""
        for ev in self.client.events(f"/v1/jobs/{self.id}/events", last_event_id, timeout):
            if ev is not None:
                yield ev

    def view(self, viewer: Union[str, Sequence[str], None] = None, *, notebook: Optional[bool] = None,
             wait: bool = False) -> LiveView:
        """Shows the job's recording in the Rerun viewer, live: what is recorded so far, then
        each new frame, until the recording is final. In a notebook, rerun's notebook viewer
        where rerun-notebook is installed; else the desktop viewer (`rerun -`, or the command
        in FRAZIL_RERUN) reading the stream on its standard input; `viewer` names another
        command. Returns a LiveView at once (the bytes are copied in a thread) unless `wait`."""
        live = self.client.view(f"/v1/jobs/{self.id}/recording.rrd", self.id, resume=True,
                                final=self._recording_final, viewer=viewer, notebook=notebook)
        return live.wait() if wait else live

    def _recording_final(self) -> bool:
        """Whether the live stream has all there will be: the recording is final, or the job
        ended without one."""
        info = self.refresh()
        rec = info.recording
        return bool(rec is not None and rec.final) or (rec is None and info.state.value in TERMINAL)

    def cancel(self) -> JobDetail:
        r = self.client.request("POST", f"/v1/jobs/{self.id}/cancel")
        self.info = JobDetail.model_validate_json(r.content)
        return self.info

    def delete(self) -> None:
        self.client.request("DELETE", f"/v1/jobs/{self.id}", expect=(204,))

    # ------------------------------------------------------------------ from this job's state
    def continue_(self, until: float, name: Optional[str] = None, priority: int = 0) -> "Job":
        """Continues this finished job to simulated time `until` (s, past its end): a new
        job, its child, that resumes from the final checkpoint with every contact's history
        and ends as one run to `until` would. It joins this job's study, if any."""
        body: dict[str, Any] = {"until": until}
        if priority:
            body["priority"] = priority
        if name is not None:
            body["name"] = name
        r = self.client.request("POST", f"/v1/jobs/{self.id}/continue", json=body, expect=(201,))
        return Job(self.client, JobDetail.model_validate_json(r.content), etag=r.headers.get("etag"))

    def branch_document(self, patch: Optional[JobInput] = None, at: Optional[float] = None) -> dict:
        """The document of a branch of this job (`branch_document` in this module); also a
        study's base: `client.study(base=job.branch_document({...}), axes=...)` starts
        every member from this job's bed."""
        return branch_document(self.id, patch, at)

    def branch(self, patch: Optional[JobInput] = None, at: Optional[float] = None, priority: int = 0) -> "Job":
        """A new job from this job's particles: at its end (with the contacts' history), or
        at snapshot time `at` (s). Its document is this job's whole document with the merge
        patch (RFC 7396) `patch` applied, e.g. `{"material": {"friction": 0.1},
        "time": {"duration": 0.1}}`; a null removes a field."""
        return self.client.submit(self.branch_document(patch, at), priority=priority)

    @property
    def lineage(self) -> Optional[dict]:
        """Where this job came from: {"kind": "continue" | "branch", "parent": id,
        "parent_time": s, "patch": {...} | None}, or None for a job started afresh."""
        lin = getattr(self.info, "lineage", None) if self.info is not None else None
        if lin is None:
            return None
        return lin.model_dump(mode="json") if hasattr(lin, "model_dump") else dict(lin)

    def parent(self) -> Optional["Job"]:
        """The job this one continues or branches from (None for a fresh job)."""
        lin = self.lineage
        return None if lin is None else self.client.job(lin["parent"])

    def ancestry(self) -> list[dict]:
        """This job's lineage, its parent's, and so on to a fresh job (nearest first);
        a parent that is gone or not yours ends the list."""
        chain, job, seen = [], self, {self.id}
        while (lin := job.lineage) is not None:
            chain.append({"job": job.id, **lin})
            if lin["parent"] in seen:
                break
            seen.add(lin["parent"])
            try:
                job = self.client.job(lin["parent"])
            except FrazilError as e:
                if e.status != 404:
                    raise
                break
        return chain

    def series(self, names: Optional[Sequence[str]] = None) -> "pandas.DataFrame":
        """The diagnostics over time as a DataFrame indexed by `time` (s); while the job runs,
        those its statistics stream carried so far (`df.attrs["source"] == "stream"`)."""
        params = {"names": ",".join(names)} if names else {}
        return _frame(SeriesOut.model_validate(self.client._json("GET", f"/v1/jobs/{self.id}/series", params=params)))

    def impacts(self) -> ImpactsOut:
        """The impact statistics per contact at first touch (proto/impacts.json): for each
        diagnostics window, histograms of the normal approach speed |v_n| and of the
        restitution its model chose, particle-particle (`.pair`) and particle-wall (`.wall`)
        apart. While the job runs, those its statistics stream carried so far
        (`.source == "stream"`). `job.plot("impacts")` draws them."""
        return ImpactsOut.model_validate(self.client._json("GET", f"/v1/jobs/{self.id}/impacts"))

    def impacts_frame(self, kind: str = "pair", quantity: str = "speed") -> "pandas.DataFrame":
        """One of the impact histograms as a DataFrame: a row per window (indexed by the
        window's end `time`, s), a column per bin (its label; for the speed the underflow
        and overflow bins included), counts of new contacts. kind: pair or wall; quantity:
        speed or restitution."""
        import pandas as pd
        if kind not in ("pair", "wall"):
            raise ValueError(f"kind must be 'pair' or 'wall', not {kind!r}")
        if quantity not in ("speed", "restitution"):
            raise ValueError(f"quantity must be 'speed' or 'restitution', not {quantity!r}")
        data = self.impacts()
        labels = data.speed_labels if quantity == "speed" else data.restitution_labels
        df = pd.DataFrame(getattr(getattr(data, kind), quantity), columns=labels,
                          index=pd.Index(data.time, name="time"), dtype="int64")
        df.attrs.update(source=data.source, job_id=data.job_id, kind=kind, quantity=quantity,
                        edges=data.speed_edges if quantity == "speed" else data.restitution_edges)
        return df

    def result(self, path: Union[str, os.PathLike, None] = None) -> "h5py.File":
        """result.h5 (downloaded to `path`, default the user's cache), opened read-only."""
        import h5py
        dest = pathlib.Path(path) if path else _cache_dir() / "jobs" / self.id / "result.h5"
        self.client.download(f"/v1/jobs/{self.id}/result.h5", dest)
        return h5py.File(dest, "r")

    def dataset(self, path: Union[str, os.PathLike, None] = None) -> "xarray.Dataset":
        """The series of result.h5 as an xarray Dataset with time as its coordinate (the
        engine writes /series/time as an HDF5 dimension scale; read with h5netcdf)."""
        import xarray as xr
        dest = pathlib.Path(path) if path else _cache_dir() / "jobs" / self.id / "result.h5"
        self.client.download(f"/v1/jobs/{self.id}/result.h5", dest)
        with xr.open_dataset(dest, engine="h5netcdf", group="series", phony_dims="access") as ds:
            return ds.load()

    def plot(self, name: str) -> bytes:
        """The service's PNG of one series over time (or `cor_profile`)."""
        return self.client.request("GET", f"/v1/jobs/{self.id}/plots/{name}.png").content

    def recording(self, path: Union[str, os.PathLike, None] = None) -> pathlib.Path:
        """Downloads the Rerun recording (`rerun FILE` opens it)."""
        dest = pathlib.Path(path) if path else _cache_dir() / "jobs" / self.id / "recording.rrd"
        return self.client.download(f"/v1/jobs/{self.id}/recording.rrd", dest)

    def fetch(self, out: Union[str, os.PathLike]) -> list[pathlib.Path]:
        """Everything the job has into folder `out`: job.json, series.csv, result.h5 and the
        recording (each once it exists). Returns the files written."""
        out = pathlib.Path(out)
        out.mkdir(parents=True, exist_ok=True)
        info = self.refresh()
        written = [out / "job.json"]
        written[0].write_text(json.dumps(info.model_dump(mode="json"), indent=2) + "\n")
        parts = [("series.csv", f"/v1/jobs/{self.id}/series.csv")]
        if info.state.value == "finished":
            parts.append(("result.h5", f"/v1/jobs/{self.id}/result.h5"))
        if info.recording is not None:
            parts.append(("recording.rrd", f"/v1/jobs/{self.id}/recording.rrd"))
        for name, route in parts:
            try:
                written.append(self.client.download(route, out / name))
            except FrazilError as e:
                if e.status != 404 or name == "result.h5":
                    raise
        return written


class Study:
    """A parameter study. `info` is the service's StudyDetail as last read; `members` its jobs."""

    def __init__(self, client: Client, info: StudyDetail):
        self.client = client
        self.info = info
        self.id = info.id

    def __repr__(self) -> str:
        return f"Study({self.id!r}, state={self.info.state!r}, jobs={self.info.jobs}, progress={self.info.progress:.2f})"

    @property
    def state(self) -> str:
        return self.info.state

    @property
    def done(self) -> bool:
        return self.state in STUDY_TERMINAL

    @property
    def members(self) -> list[StudyMember]:
        return list(self.info.members)

    def jobs(self) -> list[Job]:
        """Each member as a Job (one request each)."""
        return [self.client.job(m.id) for m in self.info.members]

    def refresh(self) -> StudyDetail:
        self.info = StudyDetail.model_validate(self.client._json("GET", f"/v1/studies/{self.id}"))
        return self.info

    def wait(self, progress: bool = False, timeout: Optional[float] = None, poll: float = 1.0) -> "Study":
        """Waits until every member has ended (a bar for the study and one per member), by the
        study's events; polls every `poll` seconds only where the service refuses them."""
        from .progress import watch
        watch([self], progress=progress, timeout=timeout, poll=poll)
        return self

    def events(self, last_event_id: Optional[str] = None, timeout: Optional[float] = None) -> Iterator[dict]:
        """The study's events as they happen: its members' `state` and `progress` events (each
        with its job_id), a member's `summary` when it finishes, `study` (counts by state,
        progress, eta_s) and `end` last; as Job.events."""
        for ev in self.client.events(f"/v1/studies/{self.id}/events", last_event_id, timeout):
            if ev is not None:
                yield ev

    def view(self, viewer: Union[str, Sequence[str], None] = None, *, notebook: Optional[bool] = None,
             wait: bool = False) -> LiveView:
        """Shows every member's recording in one Rerun viewer, live, side by side (one Rerun
        recording per member), until all are final; as Job.view."""
        live = self.client.view(f"/v1/studies/{self.id}/recording.rrd", self.id, viewer=viewer, notebook=notebook)
        return live.wait() if wait else live

    def cancel(self) -> StudyDetail:
        self.info = StudyDetail.model_validate(self.client._json("POST", f"/v1/studies/{self.id}/cancel"))
        return self.info

    def add_members(self, members: Any, priority: int = 0) -> list[StudyMember]:
        """Adds jobs to this study: a mapping label -> job document (or JSON file), pairs
        (label, document), or dicts {"label", "job"}. A document may be a branch
        (`job.branch_document(patch)`). Returns the new members; `info` is read again."""
        before = {m.id for m in self.info.members}
        body: dict[str, Any] = {"members": member_list(members)}
        if priority:
            body["priority"] = priority
        r = self.client.request("POST", f"/v1/studies/{self.id}/members", json=body, expect=(201,))
        self.info = StudyDetail.model_validate_json(r.content)
        return [m for m in self.info.members if m.id not in before]

    def delete(self) -> None:
        self.client.request("DELETE", f"/v1/studies/{self.id}", expect=(204,))

    def summary(self) -> "pandas.DataFrame":
        import pandas as pd
        s = StudySummary.model_validate(self.client._json("GET", f"/v1/studies/{self.id}/summary"))
        return pd.DataFrame([r.model_dump(mode="json") for r in s.rows]).set_index("job_id")

    def series(self, names: Optional[Sequence[str]] = None) -> dict[str, "pandas.DataFrame"]:
        """Each member's series, by label (its id where it has none); members without
        series yet are left out."""
        out = {}
        for m in self.info.members:
            try:
                out[m.label or m.id] = Job(self.client, None, job_id=m.id).series(names)
            except FrazilError as e:
                if e.status != 404:
                    raise
        return out

    def plot(self, name: str) -> bytes:
        return self.client.request("GET", f"/v1/studies/{self.id}/plots/{name}.png").content

    def fetch(self, out: Union[str, os.PathLike]) -> list[pathlib.Path]:
        """summary.csv and study.json, and each member's files in a folder of its own."""
        out = pathlib.Path(out)
        out.mkdir(parents=True, exist_ok=True)
        info = self.refresh()
        (out / "study.json").write_text(json.dumps(info.model_dump(mode="json"), indent=2) + "\n")
        written = [out / "study.json", self.client.download(f"/v1/studies/{self.id}/summary?format=csv",
                                                            out / "summary.csv")]
        for m in info.members:
            if m.state.value == "finished":
                written += Job(self.client, None, job_id=m.id).fetch(out / m.id)
        return written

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
from frazil_api import (STUDY_TERMINAL, TERMINAL, CalibrationOut, ImpactsOut, JobDetail, JobPage, JobPublic, Me, PackingOut, Preset, SeriesOut,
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


# A `where` filter (issue 29): "PATH OP VALUE" strings, or a mapping {PATH: value} (a list
# value means `in`).
WhereInput = Union[str, Sequence[str], Mapping[str, Any], None]
# The service's largest page (GET /v1/jobs?limit=).
PAGE_MAX = 1000
# The columns of `Client.jobs` before the queried fields, in this order.
JOB_COLUMNS = ("name", "label", "owner", "state", "progress", "eta_s", "study_id", "tags", "created_at",
               "finished_at", "wall_seconds", "steps", "particles")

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
    def submit(self, job: JobInput, priority: int = 0, rerun: bool = False) -> "Job":
        """Submits one job document (a dict, or the path of a JSON file); returns its Job.

        A document whose filled form and engine build equal a finished job's that you may see
        (yours, or one shared with you) runs nothing: the service answers with that job
        (200, `Content-Location`), and the Job returned has `reused` True (issue 29, dedup).
        `rerun=True` runs it again all the same (a new job, same bits)."""
        doc = load_document(job)
        body: dict[str, Any] = {"job": doc, "priority": priority}
        if rerun:
            body["rerun"] = True  # only when asked: an older service refuses an unknown key
        r = self.request("POST", "/v1/jobs", json=body, expect=(200, 201))
        j = Job(self, JobDetail.model_validate_json(r.content), etag=r.headers.get("etag"), raw=r.json())
        j.reused = r.status_code == 200
        return j

    def job(self, job_id: str) -> "Job":
        j = Job(self, None, job_id=job_id)
        j.refresh()
        return j

    def job_page(self, state: Optional[Iterable[str]] = None, study: Optional[str] = None, limit: int = 50,
                 offset: int = 0, *, where: WhereInput = None, tag: Union[str, Sequence[str], None] = None,
                 fields: Optional[Sequence[str]] = None, shared: bool = False) -> JobPage:
        """One page of the job list (newest first) as the service's JobPage: `.total`,
        `.items` (JobPublic, each with its `fields`). The filters are those of `jobs`."""
        return JobPage.model_validate(self._job_page_json(state, study, limit, offset, where, tag, fields, shared))

    def _job_page_json(self, state, study, limit, offset, where, tag, fields, shared) -> dict:
        params: dict[str, Any] = {"limit": limit, "offset": offset}
        if state:
            params["state"] = [state] if isinstance(state, str) else list(state)
        if study:
            params["study"] = study
        if where:
            params["where"] = where_list(where)
        if tag:
            params["tag"] = [tag] if isinstance(tag, str) else list(tag)
        if fields:
            params["field"] = [fields] if isinstance(fields, str) else list(fields)
        if shared:
            params["shared"] = "true"
        return self._json("GET", "/v1/jobs", params=params)

    def iter_jobs(self, state: Optional[Iterable[str]] = None, study: Optional[str] = None, *,
                  where: WhereInput = None, tag: Union[str, Sequence[str], None] = None,
                  fields: Optional[Sequence[str]] = None, shared: bool = False,
                  page_size: int = PAGE_MAX) -> Iterator["JobPublic"]:
        """Every job the filters match (newest first), page after page, as JobPublic."""
        offset = 0
        while True:
            page = self.job_page(state, study, page_size, offset, where=where, tag=tag, fields=fields, shared=shared)
            yield from page.items
            offset += len(page.items)
            if not page.items or offset >= page.total:
                return

    def jobs(self, state: Optional[Iterable[str]] = None, study: Optional[str] = None,
             limit: Optional[int] = None, offset: int = 0, *, where: WhereInput = None,
             tag: Union[str, Sequence[str], None] = None, fields: Optional[Sequence[str]] = None,
             shared: bool = False) -> "pandas.DataFrame":
        """Your jobs as a DataFrame indexed by id (newest first): name, label, owner, state,
        progress, eta_s, study_id, tags, created_at, finished_at, wall_seconds, steps,
        particles, then one column per queried field, named by its path, numbers as numbers.

        `where` filters on the filled document (every default counted), in the service's
        database: "material.friction==0.3", "restitution.model in higa,constant",
        "time.duration>=0.2"; a list of them (all must hold), or a mapping {path: value}
        (a list value means `in`). `fields` adds columns without filtering, `tag` keeps the
        jobs with all those tags, `shared` adds the jobs others shared with you. A path the
        job schema does not know is the service's 422, naming it. `limit` None reads every
        page; `df.attrs["total"]` is how many matched. `job_page` / `iter_jobs` give the
        typed items instead."""
        import pandas as pd
        rows: list[dict] = []
        total, off = 0, offset
        while True:
            size = PAGE_MAX if limit is None else min(PAGE_MAX, limit - len(rows))
            page = self._job_page_json(state, study, size, off, where, tag, fields, shared)
            rows += page["items"]
            total, off = page["total"], off + len(page["items"])
            if not page["items"] or off >= total or (limit is not None and len(rows) >= limit):
                break
        paths = list(dict.fromkeys([*(where_paths(where) if where else []),
                                    *(([fields] if isinstance(fields, str) else list(fields)) if fields else [])]))
        df = jobs_frame(rows, paths)
        df.attrs.update(total=total, offset=offset, where=where_list(where) if where else [], fields=paths)
        return df

    # ------------------------------------------------------------------ studies
    def study(self, preset: Optional[str] = None, size: Optional[str] = None, *,
              base: Optional[JobInput] = None, axes: Union[Mapping[str, Sequence], Sequence[Mapping], None] = None,
              name: Optional[str] = None, priority: int = 0, rerun: bool = False) -> "Study":
        """Creates a study: a preset (`study("paper", "reduced")`), or a base job swept over
        axes (`study(base=doc, axes={"material.friction": [0, 0.1, 0.3]})`, first axis
        outermost). Returns the Study with its members. A member whose filled document and
        engine build equal a finished job's you may see takes that job's results and runs
        nothing (issue 29), unless `rerun`."""
        body: dict[str, Any] = {"priority": priority}
        if rerun:
            body["rerun"] = True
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
        return Study(self, StudyDetail.model_validate_json(r.content), raw=r.json())

    def calibrate(self, base: JobInput, params: Union[Mapping[str, Sequence], Sequence[Union[str, Mapping]]],
                  targets: Sequence[Union[str, Mapping]], trials: int, parallel: int = 1, *, sampler: str = "tpe",
                  pruner: str = "median", seed: int = 0, sensitivity: Optional[float] = None,
                  trial_patch: Optional[Mapping] = None, startup_trials: Optional[int] = None,
                  name: Optional[str] = None, priority: int = 0, rerun: bool = False) -> "Study":
        """Creates a calibration study (docs/calibration.md): trials of `base` with `params`
        chosen by Optuna to match `targets`, `parallel` at a time, then the calibrated run.

        params: {"restitution.e": (0.3, 0.95), "restitution.v_c": (0.05, 2, "log")}, or the
        command line's strings ("restitution.e=0.3:0.95"), or dicts {"field", "low", "high",
        "scale"}. targets: dicts as the API takes them ({"series": "packing_fraction",
        "time": 0.5, "value": 0.585, "sigma": 0.005}; a curve as {"series", "curve": {"time",
        "value"} or {"csv": text}, "sigma", "space": "log"}; {"impacts": "pair_speed_mean",
        "value", "sigma"}), or strings ("packing_fraction@0.5=0.585+-0.005",
        "kinetic_energy=ke.csv+-0.05:log"). `Study.trials()` gives the table so far."""
        from .calibration_args import parse_param, parse_target
        if isinstance(params, Mapping):
            plist = []
            for field, b in params.items():
                b = list(b)
                plist.append({"field": field, "low": float(b[0]), "high": float(b[1]),
                              **({"scale": str(b[2])} if len(b) > 2 else {})})
        else:
            plist = [parse_param(p) if isinstance(p, str) else dict(p) for p in params]
        tlist = [parse_target(x) if isinstance(x, str) else dict(x) for x in targets]
        spec: dict[str, Any] = {"parameters": plist, "targets": tlist, "trials": trials, "parallel": parallel,
                                "sampler": sampler, "pruner": pruner, "seed": seed}
        for k, v in (("sensitivity", sensitivity), ("trial_patch", trial_patch), ("startup_trials", startup_trials)):
            if v is not None:
                spec[k] = dict(v) if isinstance(v, Mapping) else v
        body: dict[str, Any] = {"base": load_document(base), "calibrate": spec, "priority": priority}
        if name is not None:
            body["name"] = name
        if rerun:
            body["rerun"] = True
        r = self.request("POST", "/v1/studies", json=body, expect=(201,))
        return Study(self, StudyDetail.model_validate_json(r.content), raw=r.json())

    def get_study(self, study_id: str) -> "Study":
        raw = self._json("GET", f"/v1/studies/{study_id}")
        return Study(self, StudyDetail.model_validate(raw), raw=raw)

    def studies(self, limit: int = 50, offset: int = 0, *, tag: Union[str, Sequence[str], None] = None) -> StudyPage:
        """Your studies (newest first); `tag`: only those with all these tags."""
        params: dict[str, Any] = {"limit": limit, "offset": offset}
        if tag:
            params["tag"] = [tag] if isinstance(tag, str) else list(tag)
        return StudyPage.model_validate(self._json("GET", "/v1/studies", params=params))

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


def _where_value(v: Any) -> str:
    return v if isinstance(v, str) and not _json_like(v) else json.dumps(v, separators=(",", ":"))


def _json_like(text: str) -> bool:
    """Whether a bare string would be read as JSON by the service (so it must be quoted to stay a
    string: "true", "0.3", "null")."""
    try:
        json.loads(text)
    except ValueError:
        return False
    return True


def where_list(where: WhereInput) -> list[str]:
    """The `where` expressions as the service takes them (GET /v1/jobs?where=): strings pass
    as they are; a mapping {path: value} becomes `path==value`, and a list value `path in
    v1,v2` (each JSON, strings bare where that is unambiguous)."""
    if where is None:
        return []
    if isinstance(where, str):
        return [where]
    if isinstance(where, Mapping):
        out = []
        for path, v in where.items():
            if isinstance(v, (list, tuple)):
                if not v:
                    raise FrazilError(f"where {path}: an empty list matches nothing", field=path,
                                      hint="give at least one value, e.g. {\"material.friction\": [0, 0.3]}")
                out.append(f"{path} in " + ",".join(_where_value(x) for x in v))
            else:
                out.append(f"{path}=={_where_value(v)}")
        return out
    return [str(w) for w in where]


# `PATH OP VALUE` (ops longest first, so that <= is not read as <) or `PATH in V1,...`.
_OPS = ("==", "!=", "<=", ">=", "<", ">")


def where_paths(where: WhereInput) -> list[str]:
    """The paths a `where` names, in order, for the columns of the answer (the service checks
    the expressions themselves)."""
    if isinstance(where, Mapping):
        return [str(k) for k in where]
    paths = []
    for w in where_list(where):
        head = w.split(" in ", 1)[0] if " in " in w else w
        cut = min((i for i in (head.find(op) for op in _OPS) if i >= 0), default=len(head))
        paths.append(head[:cut].strip())
    return [p for p in paths if p]


def jobs_frame(items: Sequence[Mapping[str, Any]], paths: Sequence[str]) -> "pandas.DataFrame":
    """The job list as a DataFrame indexed by id: JOB_COLUMNS, then a column per path from each
    item's `fields` (the service's values: numbers stay numbers, a missing value is NaN/None)."""
    import pandas as pd
    rows = []
    for it in items:
        row = {"id": it["id"], **{c: it.get(c) for c in JOB_COLUMNS}}
        row["tags"] = list(it.get("tags") or [])
        fields = it.get("fields") or {}
        for p in paths:
            row[p] = fields.get(p)
        rows.append(row)
    df = pd.DataFrame(rows, columns=["id", *JOB_COLUMNS, *[p for p in paths if p not in JOB_COLUMNS]])
    for c in ("created_at", "finished_at"):
        df[c] = pd.to_datetime(df[c], utc=True, format="ISO8601")
    for p in (*paths, "progress", "eta_s", "wall_seconds", "steps", "particles"):
        # a column of numbers (some missing) as numbers (floats where some are missing), not objects
        col = df[p]
        if col.dtype == object and len(col) and all(v is None or (isinstance(v, (int, float)) and not isinstance(v, bool))
                                                    for v in col):
            df[p] = pd.to_numeric(col)
    return df.set_index("id")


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


class _Record:
    """Tags, a note and sharing: what a job and a study have alike (issue 29). The owner
    sets them; a job or study shared with you can be read, never changed (403)."""

    client: Client
    id: str
    info: Any
    _raw: Optional[dict]
    _route = ""

    def _field(self, name: str, default: Any = None) -> Any:
        """A field of the detail as last read: the model's, else the answer's own JSON (so a
        field the models do not carry yet is not lost)."""
        if self.info is None:
            self.refresh()
        if name in type(self.info).model_fields:
            v = getattr(self.info, name)
            return v.model_dump(mode="json") if hasattr(v, "model_dump") else v
        return (self._raw or {}).get(name, default)

    def _set_detail(self, r: httpx.Response) -> None:
        raise NotImplementedError

    @property
    def tags(self) -> list[str]:
        return list(self._field("tags") or [])

    def update(self, tags: Optional[Sequence[str]] = None, note: Optional[str] = None) -> Any:
        """Sets the tags (replacing them) and/or the note; returns the detail, as read again.
        Tags: at most 32, each 1-64 characters of letters, digits and _ . : -"""
        body: dict[str, Any] = {}
        if tags is not None:
            body["tags"] = [tags] if isinstance(tags, str) else list(tags)
        if note is not None:
            body["note"] = note
        if not body:
            raise FrazilError("nothing to update", hint="give tags=[...] and/or note=\"...\"")
        self._set_detail(self.client.request("PATCH", f"{self._route}/{self.id}", json=body))
        return self.info

    def tag(self, *add: str, remove: Sequence[str] = ()) -> list[str]:
        """Adds tags and removes others; returns the tags now (as the service keeps them)."""
        drop = {remove} if isinstance(remove, str) else set(remove)
        self.refresh()
        now = [t for t in dict.fromkeys([*self.tags, *add]) if t not in drop]
        if set(now) != set(self.tags):
            self.update(tags=now)
        return self.tags

    def note(self, text: Optional[str] = None) -> str:
        """The note; with `text`, sets it first ("" clears it)."""
        if text is not None:
            self.update(note=text)
        else:
            self.refresh()
        return str(self._field("note") or "")

    def sharing(self) -> dict:
        """Who may see this besides you: {"users": [names], "everyone": bool} (owner only)."""
        return self.client._json("GET", f"{self._route}/{self.id}/sharing")

    def share(self, *users: str, everyone: Optional[bool] = None, remove: Sequence[str] = (),
              replace: bool = False) -> dict:
        """Shares this, read-only, with named users (added to those who have it, unless
        `replace`), or with everyone on the server (`everyone=True`; False takes that back);
        `remove` unshares users. They can see, fetch, plot, branch and rerun it, never cancel,
        delete, tag or share it. Takes effect at their next request. Returns the sharing now."""
        drop = {remove} if isinstance(remove, str) else set(remove)
        now = {"users": [], "everyone": False} if replace else self.sharing()
        names = [u for u in dict.fromkeys([*now.get("users", []), *users]) if u not in drop]
        body = {"users": names, "everyone": bool(now.get("everyone")) if everyone is None else bool(everyone)}
        return self.client._json("PUT", f"{self._route}/{self.id}/sharing", json=body)


class Job(_Record):
    """One job of the service. `info` is the service's JobDetail as last read. `reused` is
    True when `Client.submit` found this finished job under the same filled document and
    engine build, and ran nothing."""

    _route = "/v1/jobs"

    def __init__(self, client: Client, info: Optional[JobDetail], job_id: Optional[str] = None,
                 etag: Optional[str] = None, raw: Optional[dict] = None):
        self.client = client
        self.info = info
        self.id = info.id if info is not None else job_id
        self._etag = etag
        self._raw = raw
        self.reused = False

    def _set_detail(self, r: httpx.Response) -> None:
        self.info = JobDetail.model_validate_json(r.content)
        self._raw = r.json()
        self._etag = None  # the PATCH answer has no ETag: the next read is a full one

    @property
    def document(self) -> dict:
        """The job as the engine filled it and ran it (every default, the seed)."""
        return dict(self._field("job") or {})

    @property
    def submitted(self) -> Optional[dict]:
        """The job document as it was submitted."""
        return self._field("submitted")

    @property
    def provenance(self) -> Optional[dict]:
        """How it ran, once there is a result: {"engine_version", "commit", "build_info",
        "wall_seconds", "segments": [{kind, worker_id, host, simd, threads, started,
        first_step, last_step, wall_seconds}, ...]} (one segment per attempt or resume)."""
        self.refresh()
        return self._field("provenance")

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
            self._raw = r.json()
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
        self._set_detail(self.client.request("POST", f"/v1/jobs/{self.id}/cancel"))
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
        return Job(self.client, JobDetail.model_validate_json(r.content), etag=r.headers.get("etag"), raw=r.json())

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
        """Everything the job has into folder `out`, as `frazil-engine run` lays out its own:
        job.json (the document the engine filled and ran, which `frazil submit` or
        `frazil-engine run` take as it is), submitted.json (as submitted), record.json (the
        service's record: state, provenance, tags, note, sharing, content hash), series.csv,
        result.h5 with result.xdmf beside it (ParaView opens it there) and the recording
        (each once it exists). Returns the files written."""
        out = pathlib.Path(out)
        out.mkdir(parents=True, exist_ok=True)
        info = self.refresh()
        written = []
        for name, doc in (("job.json", self.document), ("submitted.json", self.submitted),
                          ("record.json", self._raw or info.model_dump(mode="json"))):
            if doc is not None:
                (out / name).write_text(json.dumps(doc, indent=2) + "\n")
                written.append(out / name)
        parts = [("series.csv", f"/v1/jobs/{self.id}/series.csv")]
        if info.state.value == "finished":
            parts += [("result.h5", f"/v1/jobs/{self.id}/result.h5"), ("result.xdmf", f"/v1/jobs/{self.id}/result.xdmf")]
        if info.recording is not None:
            parts.append(("recording.rrd", f"/v1/jobs/{self.id}/recording.rrd"))
        for name, route in parts:
            try:
                written.append(self.client.download(route, out / name))
            except FrazilError as e:
                if e.status != 404 or name == "result.h5":
                    raise
        return written


class Study(_Record):
    """A parameter study. `info` is the service's StudyDetail as last read; `members` its jobs."""

    _route = "/v1/studies"

    def __init__(self, client: Client, info: StudyDetail, raw: Optional[dict] = None):
        self.client = client
        self.info = info
        self.id = info.id
        self._raw = raw

    def _set_detail(self, r: httpx.Response) -> None:
        self.info = StudyDetail.model_validate_json(r.content)
        self._raw = r.json()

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
        self._raw = self.client._json("GET", f"/v1/studies/{self.id}")
        self.info = StudyDetail.model_validate(self._raw)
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
        self._set_detail(self.client.request("POST", f"/v1/studies/{self.id}/cancel"))
        return self.info

    def add_members(self, members: Any, priority: int = 0, rerun: bool = False) -> list[StudyMember]:
        """Adds jobs to this study: a mapping label -> job document (or JSON file), pairs
        (label, document), or dicts {"label", "job"}. A document may be a branch
        (`job.branch_document(patch)`). Returns the new members; `info` is read again. As in
        `Client.study`, a member that already ran takes that job's results unless `rerun`."""
        before = {m.id for m in self.info.members}
        body: dict[str, Any] = {"members": member_list(members)}
        if priority:
            body["priority"] = priority
        if rerun:
            body["rerun"] = True
        r = self.client.request("POST", f"/v1/studies/{self.id}/members", json=body, expect=(201,))
        self._set_detail(r)
        return [m for m in self.info.members if m.id not in before]

    def delete(self) -> None:
        self.client.request("DELETE", f"/v1/studies/{self.id}", expect=(204,))

    def summary(self) -> "pandas.DataFrame":
        """A row per member, indexed by job_id: label, state, one column per swept axis (named
        by its path, e.g. material.friction; numbers as numbers), then the final statistics
        and wall time. `df.attrs["axes"]` lists the axis columns."""
        import pandas as pd
        s = StudySummary.model_validate(self.client._json("GET", f"/v1/studies/{self.id}/summary"))
        # The axis columns are the rows' extra fields (SummaryRow allows them), named in s.axes.
        df = pd.DataFrame([r.model_dump(mode="json") for r in s.rows])
        axes = [a for a in s.axes if a in df.columns]
        lead = [c for c in ("job_id", "label") if c in df.columns]
        df = df[[*lead, *axes, *[c for c in df.columns if c not in (*lead, *axes)]]]
        df.attrs["axes"] = axes
        return df.set_index("job_id")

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
        """A comparison plot (kinetic_energy, ...); a calibration's: calibration/convergence,
        calibration/targets."""
        return self.client.request("GET", f"/v1/studies/{self.id}/plots/{name}.png").content

    @property
    def calibration(self) -> Optional[CalibrationOut]:
        """A calibration study's state as last read (refresh() reads it again); None otherwise."""
        return self.info.calibration

    def trials(self) -> "pandas.DataFrame":
        """A calibration's trial table, indexed by trial number: state, one column per
        parameter (its field), loss (a pruned trial's: its loss so far), job_id, step (where
        a pruned one stopped), message. `df.attrs` has best_params, best_loss, state."""
        import pandas as pd
        cal = CalibrationOut.model_validate(self.client._json("GET", f"/v1/studies/{self.id}/trials"))
        rows = [{"number": t.number, "state": t.state, **t.params, "loss": t.loss, "job_id": t.job_id,
                 "step": t.step, "message": t.message} for t in cal.trials]
        fields = [p["field"] for p in (self.info.spec.get("calibrate") or {}).get("parameters", [])]
        df = pd.DataFrame(rows, columns=["number", "state", *fields, "loss", "job_id", "step", "message"])
        df.attrs.update(best_params=cal.best_params, best_loss=cal.best_loss, state=cal.state,
                        calibrated_job_id=cal.calibrated_job_id)
        return df.set_index("number")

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

"""One job's Rerun recording: the logging path shared by live recording, convert and bench.

`JobRecording` takes decoded v1 messages (`frazil_proto.codec.Frame`, `Stats`, `Status`)
and the job document, and logs them to one RecordingStream (application id "frazil",
recording id = the job id) with one or two sinks (`set_sinks`): a binary stream whose
reads go to the .rrd (an `AppendOnlyRrd`: readers see only whole messages, and an existing
recording gains a segment instead of being replaced), or rerun's own file sink for a file
written whole (convert); and, with `connect`, a gRPC sink to a remote viewer. Every call
is logged once and fanned out by rerun. `commit` moves what has been logged into the file;
the recorder calls it every few tenths of a second, and `close` calls it last.
"""
from __future__ import annotations

import json
import logging
import pathlib
import time
from typing import Mapping, Optional

import numpy as np
import rerun as rr

from frazil_proto import codec


from . import colormap, impact_plots, layout
from .rrd_file import AppendOnlyRrd

log = logging.getLogger("frazil_viewer")

_STATE_LEVEL = {
    codec.JobState.Queued: rr.TextLogLevel.INFO,
    codec.JobState.Running: rr.TextLogLevel.INFO,
    codec.JobState.Finished: rr.TextLogLevel.INFO,
    codec.JobState.Failed: rr.TextLogLevel.ERROR,
    codec.JobState.Cancelled: rr.TextLogLevel.WARN,
}
SERIES_BATCH_S = 1.0
# With a live viewer attached a blocking flush waits for the viewer too (rerun flushes every
# sink of a stream together), so the periodic commits take what rerun's batcher has already
# handed to the binary stream (it does so every few milliseconds) instead; close flushes all,
# waiting at most this long for the viewer.
LIVE_FLUSH_TIMEOUT_S = 30.0
TERMINAL_STATES = (codec.JobState.Finished, codec.JobState.Failed, codec.JobState.Cancelled)


class JobRecording:
    """Everything one job logs; see layout.py for the entity paths."""

    def __init__(self, job_id: str, path: Optional[pathlib.Path] = None, *, connect: Optional[str] = None,
                 speed_max: float = colormap.SPEED_MAX, series_batch_s: float = SERIES_BATCH_S,
                 append: bool = True):
        """`append`: path is a job's live recording (AppendOnlyRrd); False: a file written
        whole in one go by rerun's own sink (convert, which renames it into place)."""
        if path is None and not connect:
            raise ValueError("a JobRecording needs a file, a viewer to connect to, or both")
        self.job_id = job_id
        self.path = pathlib.Path(path) if path is not None else None
        self.speed_max = float(speed_max)
        blueprint = layout.default_blueprint(self.speed_max)
        self._file: Optional[AppendOnlyRrd] = None
        self._file_bytes: Optional[rr.BinaryStream] = None
        self.live = bool(connect)
        if self.path is not None and append:
            self._file = AppendOnlyRrd(self.path)   # may raise RecordingBusy: nothing logged yet
        try:
            self.out = rr.RecordingStream(layout.APPLICATION_ID, recording_id=job_id)
            sinks = []
            if self._file is not None:
                self._file_bytes = self.out.binary_stream()
                sinks.append(self._file_bytes)
            elif self.path is not None:
                self.path.parent.mkdir(parents=True, exist_ok=True)
                sinks.append(rr.FileSink(str(self.path)))
            if connect:
                sinks.append(rr.GrpcSink(connect))
            self.out.set_sinks(*sinks)
        except BaseException:
            if self._file is not None:
                self._file.close(final=False)     # nothing of this segment written: the lock goes
            raise
        # Active as well as default: a viewer that lays out a heuristic blueprint before
        # this one has loaded (it happens when opening a file) still switches to it.
        self.out.send_blueprint(blueprint, make_active=True, make_default=True)
        self.time = 0.0
        self.step = 0
        self.frames = 0                    # frames logged
        self.stats = 0                     # statistics messages logged
        self.last_frame_step: Optional[int] = None   # the newest step logged
        self._frame_steps: set = set()
        self._uncommitted_steps: set = set()   # logged, not yet named in the index's frame_steps
        self.state: Optional[int] = None
        self.status_text: Optional[str] = None
        self.job: Optional[dict] = None
        self.restitution: Optional[dict] = None   # the engine's COR profiles (log_job)
        self.y_mid: Optional[float] = None
        self._radius_by_id = np.zeros(0, np.float32)
        self._radius_known = np.zeros(0, bool)
        self._logged_radii_ids: Optional[np.ndarray] = None
        self._series_seen: set = set()
        # Statistics are sent as columns, one chunk per series per batch: a chunk carries
        # about 1.4 kB of schema in the file, so one chunk per value would dominate the
        # .rrd of a small job.
        self.series_batch_s = series_batch_s
        self._series_buf: dict = {}
        self._series_sent_at = time.monotonic()
        self.impacts = impact_plots.ImpactCharts()
        self._log_static()

    # ------------------------------------------------------------------ static data

    def _log_static(self) -> None:
        self.out.log("/", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        img = colormap.colorbar_image(256, 12)
        ticks = np.array([[0.0, 21.0], [127.5, 21.0], [255.0, 21.0]])
        labels = ["0", f"{self.speed_max / 2:g}", f"{self.speed_max:g} m/s"]
        self.out.log(layout.COLORBAR, rr.Image(img), static=True)
        self.out.log(f"{layout.COLORBAR}/ticks", rr.Points2D(ticks, labels=labels, radii=-1.0,
                                                              colors=[200, 200, 200]), static=True)

    def log_job(self, job: Mapping, restitution: Optional[Mapping] = None) -> None:
        """The job document (all defaults filled in): text, COR profile, domain, slice plane.
        restitution: the engine's profiles and labels ({"pair": {"label", "speeds", "e"},
        "wall": ...}, the wall only where it differs: the service's document reply, or the
        run's restitution.json); e(v0) is drawn as the engine sampled it (issue 30)."""
        self.job = dict(job)
        self.restitution = dict(restitution) if isinstance(restitution, Mapping) else None
        domain = self.job.get("domain", {})
        if "size_y" in domain:
            self.y_mid = 0.5 * float(domain["size_y"])
        doc = (
            f"# Job `{self.job_id}`: {self.job.get('name', '')}\n\n"
            f"- Particle colour: {colormap.COLORMAP_NAME} of the speed |v|, linear from 0 to "
            f"{self.speed_max:g} m/s, clipped above.\n"
            f"- Central slice: particles with |y - y_mid| < R, y_mid = "
            + (f"{self.y_mid:g} m (half the footprint's y size).\n" if self.y_mid is not None
               else "the middle of the frame's y range.\n")
            + f"- Restitution, particle-particle: {self._describe_cor('restitution')}; "
            f"particle-wall: {self._describe_cor('wall')}.\n\n"
            "```json\n" + json.dumps(self.job, indent=2, sort_keys=True) + "\n```\n"
        )
        self.out.log(layout.JOB, rr.TextDocument(doc, media_type=rr.MediaType.MARKDOWN), static=True)
        self._log_cor()
        self._log_domain()
        scene = self._scene()
        if scene is not None:
            # The same blueprint with the default cameras, which need the domain: sent again,
            # active, so a viewer that opens the file or watches live starts with them.
            self.out.send_blueprint(layout.default_blueprint(self.speed_max, scene), make_active=True,
                                    make_default=True)

    def _scene(self) -> Optional[layout.Scene]:
        domain = self.job.get("domain", {})
        top = self._cloud_top()
        try:
            sx, sy = float(domain["size_x"]), float(domain["size_y"])
        except (KeyError, TypeError, ValueError):
            return None
        if top is None or self.y_mid is None:
            return None
        return layout.Scene(sx, sy, top, self.y_mid)

    def _profile(self, which: str) -> Optional[Mapping]:
        """The engine's profile of the pairs ("restitution") or of the walls ("wall")."""
        prof = self.restitution or {}
        pair = prof.get("pair")
        return pair if which == "restitution" else prof.get("wall", pair)

    def _describe_cor(self, which: str) -> str:
        p = self._profile(which)
        return str(p.get("label", "malformed")) if isinstance(p, Mapping) else "not given"

    def _log_cor(self) -> None:
        # Drawn in a 2D view, whose y axis points down: the transform flips it so that e
        # reads upwards, while the logged points stay the true (v0 [m/s], e) pairs.
        vmax = 3.0
        pair, wall = self._profile("restitution"), self._profile("wall")
        curves = [(layout.COR_PROFILE, pair, "particle-particle" if wall is not pair else
                   "particles and walls", [235, 235, 235])]
        if wall is not None and wall is not pair:
            curves.append((f"{layout.COR_PROFILE}/wall", wall, "particle-wall", [240, 140, 60]))
        strips = []
        for path, prof, name, color in curves:
            if not prof:
                continue
            try:
                v = np.asarray(prof["speeds"], dtype=float)
                e = np.asarray(prof["e"], dtype=float)
                if v.shape != e.shape or v.ndim != 1:
                    raise ValueError(f"{v.shape[0]} speeds for {e.shape[0]} values of e")
            except (KeyError, TypeError, ValueError) as exc:
                log.warning("job %s: cannot draw the %s COR profile: %s", self.job_id, name, exc)
                continue
            keep = v <= vmax  # the axis is linear, 0 to vmax m/s
            self.out.log(path, rr.LineStrips2D([np.c_[v[keep], e[keep]]], colors=[color], radii=-1.5), static=True)
            strips.append((path, f"{name}: {prof.get('label', '?')}", color))
        if not strips:
            return
        self.out.log(layout.COR_PROFILE, rr.Transform3D(scale=[1.0, -1.0, 1.0]), static=True)
        self.out.log(f"{layout.COR_PROFILE}/axes", rr.LineStrips2D(
            [[[0, 0], [vmax, 0]], [[0, 0], [0, 1.0]]], colors=[[170, 170, 170]], radii=-0.75), static=True)
        ticks = [[float(v), -0.06] for v in range(int(vmax) + 1)] + [[-0.2, 0.5], [-0.2, 1.0]]
        labels = [str(v) for v in range(int(vmax))] + [f"{int(vmax)} m/s", "0.5", "e = 1"]
        self.out.log(f"{layout.COR_PROFILE}/ticks", rr.Points2D(ticks, labels=labels, radii=-1.0,
                                                                 colors=[200, 200, 200]), static=True)
        # The legend: one label per curve, in the curve's colour, under the curves.
        where = [[1.45, 0.12 + 0.13 * k] for k in range(len(strips))]
        self.out.log(f"{layout.COR_PROFILE}/legend", rr.Points2D(where, labels=[t for _, t, _ in strips],
                                                                  colors=[c for _, _, c in strips], radii=-1.0),
                     static=True)

    def _log_domain(self) -> None:
        domain = self.job.get("domain", {})
        if "size_x" not in domain or "size_y" not in domain:
            return
        sx, sy = float(domain["size_x"]), float(domain["size_y"])
        ground = [[0, 0, 0], [sx, 0, 0], [sx, sy, 0], [0, sy, 0], [0, 0, 0]]
        self.out.log(layout.DOMAIN, rr.LineStrips3D([ground], colors=[[160, 160, 160]], radii=-1.0,
                                                    labels=[f"ground {sx:g} x {sy:g} m"]), static=True)
        # The slice plane y = y_mid, from the ground to the top of the inserted cloud.
        top = self._cloud_top()
        if self.y_mid is not None and top is not None:
            y = self.y_mid
            plane = [[0, y, 0], [sx, y, 0], [sx, y, top], [0, y, top], [0, y, 0]]
            self.out.log(layout.SLICE_PLANE, rr.LineStrips3D([plane], colors=[[120, 120, 120]], radii=-0.75),
                         static=True)

    def _cloud_top(self) -> Optional[float]:
        ins = self.job.get("insertion", {})
        try:
            grid = ins["grid"]
            r = float(ins.get("radius_max", ins["radius"]))
            return float(ins["base_height"]) + (int(grid[2]) - 1) * float(ins["spacing"]) + r
        except (KeyError, TypeError, ValueError, IndexError):
            return None

    # ------------------------------------------------------------------ time-varying data

    def _seen(self, time_s: float, step: int) -> None:
        if step >= self.step:
            self.time, self.step = float(time_s), int(step)

    def _set_time(self, time_s: float, step: int) -> None:
        self._seen(time_s, step)
        self.out.set_time(layout.TIMELINE_TIME, duration=float(time_s))
        self.out.set_time(layout.TIMELINE_STEP, sequence=int(step))

    def _radii_for(self, ids: np.ndarray, radii: Optional[np.ndarray]):
        """Updates the radius store from a frame; returns (radii aligned to ids or None, all known)."""
        n_needed = int(ids.max()) + 1 if ids.shape[0] else 0
        if n_needed > self._radius_by_id.shape[0]:
            grow = n_needed - self._radius_by_id.shape[0]
            self._radius_by_id = np.concatenate([self._radius_by_id, np.zeros(grow, np.float32)])
            self._radius_known = np.concatenate([self._radius_known, np.zeros(grow, bool)])
        if radii is not None:
            self._radius_by_id[ids] = radii
            self._radius_known[ids] = True
            return np.asarray(radii, np.float32), True
        if ids.shape[0] == 0 or not self._radius_known[ids].all():
            return None, False
        return self._radius_by_id[ids], True

    def log_frame(self, frame: codec.Frame) -> bool:
        """Logs one frame unless a frame of the same step was logged already (the
        latest_frame reply and the subscription can deliver the same one); older frames
        arriving after newer ones are logged at their own time. Returns whether radii are
        known for all its particles (False: the caller should ask the engine for them)."""
        step = int(frame.step)
        if step in self._frame_steps:
            return True
        self._frame_steps.add(step)
        self._uncommitted_steps.add(step)
        self.last_frame_step = step if self.last_frame_step is None else max(step, self.last_frame_step)
        self._set_time(frame.time, frame.step)
        ids = frame.ids
        radii, known = self._radii_for(ids, frame.radii)
        colors = colormap.speed_colors(frame.velocities, self.speed_max)
        pos = frame.positions
        self.out.log(layout.PARTICLES, rr.Points3D.from_fields(positions=pos, colors=colors))
        if radii is not None and (self._logged_radii_ids is None or frame.radii is not None
                                  or not np.array_equal(self._logged_radii_ids, ids)):
            self.out.log(layout.PARTICLES, rr.Points3D.from_fields(radii=radii))
            self._logged_radii_ids = np.array(ids, copy=True)
        if radii is not None and pos.shape[0]:
            y_mid = self.y_mid if self.y_mid is not None else 0.5 * float(pos[:, 1].min() + pos[:, 1].max())
            cut = np.abs(pos[:, 1] - np.float32(y_mid)) < radii
            self.out.log(layout.SLICE, rr.Points3D.from_fields(positions=pos[cut], colors=colors[cut],
                                                               radii=radii[cut]))
        self.frames += 1
        return known

    def log_stats(self, stats: codec.Stats) -> None:
        """Queues one statistics message; the series go out at least every series_batch_s
        seconds (wall clock), and on flush and close."""
        self._seen(stats.time, stats.step)
        t, step = float(stats.time), int(stats.step)
        for name, value in stats.values.items():
            if name in layout.INDEX_NAMES:
                continue
            path = layout.series_path(name)
            if path not in self._series_seen:
                self._series_seen.add(path)
                self.out.log(path, rr.SeriesLines(names=layout.series_label(name)), static=True)
            buf = self._series_buf.setdefault(path, ([], [], []))
            buf[0].append(t)
            buf[1].append(step)
            buf[2].append(float(value))
        self.stats += 1
        if stats.impacts is not None:  # the window's impact statistics, as bar charts at its time
            self._set_time(t, step)
            self.impacts.log(self.out, stats)
        if time.monotonic() - self._series_sent_at >= self.series_batch_s:
            self.send_series()

    def send_series(self) -> None:
        for path, (times, steps, values) in self._series_buf.items():
            if not times:
                continue
            self.out.send_columns(
                path,
                indexes=[rr.TimeColumn(layout.TIMELINE_TIME, duration=np.asarray(times, np.float64)),
                         rr.TimeColumn(layout.TIMELINE_STEP, sequence=np.asarray(steps, np.int64))],
                columns=rr.Scalars.columns(scalars=np.asarray(values, np.float64)))
        self._series_buf = {}
        self._series_sent_at = time.monotonic()

    def log_status(self, status: codec.Status) -> bool:
        """Logs a state change (or a new message) at the job's latest time; returns whether
        anything was logged. Progress-only updates are not logged."""
        text = status.state_name + (f": {status.message}" if status.message else "")
        if status.state == self.state and text == self.status_text:
            return False
        self.state, self.status_text = status.state, text
        self._set_time(self.time, self.step)
        if status.state == codec.JobState.Running and status.progress > 0:
            text += f" (progress {100 * status.progress:.0f} %)"
        self.out.log(layout.STATUS, rr.TextLog(text, level=_STATE_LEVEL.get(status.state, rr.TextLogLevel.INFO)))
        return True

    def note(self, text: str, level=rr.TextLogLevel.INFO) -> None:
        """A line in the status log that is not a job state (e.g. where a conversion came from)."""
        self._set_time(self.time, self.step)
        self.out.log(layout.STATUS, rr.TextLog(text, level=level))

    @property
    def finished(self) -> bool:
        return self.state in TERMINAL_STATES

    # ------------------------------------------------------------------ completeness (issue 28)

    def recorded_steps(self) -> set:
        """The steps with a frame in the recording: every segment of the file, this one's too."""
        prior = self._file.frame_steps if self._file is not None else set()
        return prior | self._frame_steps

    def count_dropped(self, n: int) -> None:
        """Frames of this job the live stream dropped (counted in the index, all segments)."""
        if self._file is not None and n > 0:
            self._file.dropped += int(n)

    @property
    def dropped(self) -> int:
        return self._file.dropped if self._file is not None else 0

    @property
    def filled(self) -> int:
        return self._file.filled if self._file is not None else 0

    def log_filled_frame(self, frame: codec.Frame) -> bool:
        """A snapshot of the job's result that the live stream did not bring: logged at its
        own time like any frame, and counted as filled. Returns whether it was logged."""
        if int(frame.step) in self.recorded_steps():
            return False
        self.log_frame(frame)
        if self._file is not None:
            self._file.filled += 1
        return True

    def commit(self) -> int:
        """Writes what has been logged to the file as whole messages; returns the bytes added.
        Statistics still waiting for their batch stay queued (send_series sends them).
        Without a live viewer everything logged so far is flushed first; with one, the
        commit takes what rerun has already passed on (LIVE_FLUSH_TIMEOUT_S says why)."""
        if self._file is None or self._file.closed:
            return 0
        steps, self._uncommitted_steps = self._uncommitted_steps, set()
        data = self._file_bytes.read(flush=not self.live)
        # Named in the index with the bytes that hold them (with a live viewer attached, a
        # frame rerun has not passed on yet is named one commit early).
        self._file.frame_steps |= steps
        return self._file.append(data) if data else 0

    @property
    def segments(self) -> int:
        """Segments in the file (recorder sessions), this one included (1 for a new recording)."""
        return self._file.segments if self._file is not None else 0

    def _flush_all(self) -> None:
        try:
            self.out.flush(timeout_sec=LIVE_FLUSH_TIMEOUT_S if self.live else 1e38)
        except Exception as exc:  # the live viewer did not take the data in time
            log.warning("job %s: flushing to the live viewer %s: %s", self.job_id,
                        "timed out" if "imeout" in str(exc) else "failed", exc)

    def flush(self) -> None:
        self.send_series()
        self._flush_all()
        self.commit()

    def close(self, final: bool = True, complete: Optional[bool] = None) -> None:
        """Flushes and closes the file, complete and readable when this returns. `final`:
        the job's recording is over (False when the recorder stops while the job runs);
        `complete`: with final, whether every snapshot of the job's result has a frame here
        (None: no result to compare with, e.g. a failed job)."""
        try:
            self.send_series()
            self._flush_all()
            self.commit()
        finally:
            # Even when the file cannot be written (its folder was removed: issue 27,
            # findings 14, 15), the stream and the file descriptor are let go.
            self.out.disconnect()
            if self._file is not None:
                try:
                    self.commit()             # whatever the stream wrote as it disconnected
                finally:
                    self._file.frame_steps |= self._uncommitted_steps
                    self._file.close(final, complete)

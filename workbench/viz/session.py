"""Session logs into a recording, columnar: one ``send_columns`` per channel and block.

`SessionSink` takes blocks as they are produced (a live acquisition or trial) or as they are
read back (``workbench view``); both go through the same code. The hysteresis loop is logged as
one line strip per ``LOOP_S`` segment at the segment's end time, so a trailing time range
shows the recent loop; the error r − y is derived where a log has a reference.
"""

from __future__ import annotations

import json
from collections.abc import Mapping

import numpy as np
import rerun as rr

from workbench.signals import COMMAND, DISPLACEMENT, REFERENCE, T_NS
from workbench.viz import entities as E

LOOP_S = 0.01
BLOCK = 100_000


class SessionSink:
    """``ranges`` (command, displacement) scale the loop to a unit square — volts and
    micrometres differ by an order of magnitude, and a 2D view keeps its aspect ratio; by
    default the first block's ranges are taken (a live session does not know its own)."""

    def __init__(self, rec: rr.RecordingStream, names: list[str], *, prefix: str = "",
                 units: Mapping[str, str] | None = None,
                 ranges: tuple[tuple[float, float], tuple[float, float]] | None = None,
                 tracks: str = DISPLACEMENT.name):
        """``tracks``: the channel the reference is for (a stick–slip end-effector)."""
        self.rec, self.names, self.prefix = rec, [n for n in names if n != T_NS.name], prefix
        self.tracks = tracks
        self.ranges = ranges
        self.units = dict(units or {})
        self.samples = 0
        self._loop_t: list[np.ndarray] = []
        self._loop_xy: list[np.ndarray] = []
        self._loop_next = None
        for name in self.names:  # series names and units, once
            unit = self.units.get(name, "")
            rec.log(E.channel_path(name, prefix),
                    rr.SeriesLines(names=f"{name} [{unit}]" if unit else name), static=True)
        if E.has_reference(self.names):
            rec.log(E.derived_path(E.ERROR, prefix),
                    rr.SeriesLines(names=f"r − y [{self.units.get(tracks, '')}]"),
                    static=True)

    def metadata(self, session: Mapping, end: Mapping | None = None) -> None:
        """At t = 0, not static: a reader repeats static data in every row it returns."""
        self.rec.send_columns(
            f"{self.prefix}{E.METADATA}",
            indexes=[rr.TimeColumn(E.TIMELINE, duration=np.zeros(1, "timedelta64[ns]"))],
            columns=rr.TextDocument.columns(text=[markdown_of(session, end)],
                                            media_type=[rr.MediaType.MARKDOWN]))

    def block(self, block: Mapping[str, np.ndarray]) -> None:
        t = np.asarray(block[T_NS.name], dtype=np.int64)
        for start in range(0, t.size, BLOCK):
            self._send({k: np.asarray(v)[start:start + BLOCK] for k, v in block.items()})

    def _send(self, block: Mapping[str, np.ndarray]) -> None:
        t = np.asarray(block[T_NS.name], dtype=np.int64)
        if not t.size:
            return
        index = [rr.TimeColumn(E.TIMELINE, duration=t.view("timedelta64[ns]")),
                 rr.TimeColumn(E.SAMPLE_TIMELINE,
                               sequence=np.arange(self.samples, self.samples + t.size))]
        self.samples += t.size
        for name in self.names:
            if name in block:
                self.rec.send_columns(E.channel_path(name, self.prefix), indexes=index,
                                      columns=rr.Scalars.columns(
                                          scalars=np.asarray(block[name], dtype=np.float64)))
        if REFERENCE.name in block and self.tracks in block:
            err = np.asarray(block[REFERENCE.name]) - np.asarray(block[self.tracks])
            self.rec.send_columns(E.derived_path(E.ERROR, self.prefix), indexes=index,
                                  columns=rr.Scalars.columns(scalars=err))
        if COMMAND.name in block and DISPLACEMENT.name in block:
            self._loop(t, np.asarray(block[COMMAND.name]), np.asarray(block[DISPLACEMENT.name]))

    def _loop(self, t, u, y) -> None:
        """Line strips of the scaled (command, −displacement) per LOOP_S segment (2D views
        point y down)."""
        if self.ranges is None:
            self.ranges = ((float(u.min()), float(u.max())), (float(y.min()), float(y.max())))
        (u0, u1), (y0, y1) = self.ranges
        u = (u - u0) / ((u1 - u0) or 1.0)
        y = (y - y0) / ((y1 - y0) or 1.0)
        period = round(LOOP_S * 1e9)
        seg = t // period
        cuts = np.flatnonzero(np.diff(seg)) + 1
        bounds = np.concatenate([[0], cuts, [t.size]])
        times, strips = [], []
        for a, b in zip(bounds[:-1], bounds[1:]):
            lo = max(a - 1, 0)  # overlap one sample so consecutive strips join
            strips.append(np.column_stack([u[lo:b], -y[lo:b]]))
            times.append(t[b - 1])
        if strips:
            self.rec.send_columns(
                f"{self.prefix}{E.LOOP}",
                indexes=[rr.TimeColumn(E.TIMELINE,
                                       duration=np.asarray(times, np.int64).view(
                                           "timedelta64[ns]"))],
                columns=rr.LineStrips2D.columns(strips=strips))


def markdown_of(session: Mapping, end: Mapping | None = None) -> str:
    """The session record as a readable page: the headline facts, then everything."""
    kind = session.get("kind", "session")
    plant = session.get("plant", {})
    lines = [f"# {kind}: {plant.get('name', '?')}", ""]
    facts = {"plant": plant.get("spec"), "rate": f"{session.get('rate_hz')} Hz",
             "seed": session.get("seed"),
             "excitation": (session.get("excitation") or {}).get("kind"),
             "reference": json.dumps(session.get("reference")) if session.get("reference")
             else None,
             "controller": json.dumps(session.get("controller")) if session.get("controller")
             else None,
             "status": (end or {}).get("status"), "created": session.get("created_utc")}
    lines += ["| | |", "|---|---|"] + [f"| {k} | {v} |" for k, v in facts.items() if v]
    lines += ["", "## session record", "", "```json",
              json.dumps(session, indent=1, default=str)[:20000], "```"]
    return "\n".join(lines)


def log_sessions(rec: rr.RecordingStream, logs: list, labels: list[str] | None = None) -> None:
    """Session logs read back (`workbench.logs.read_log`): one alone at the root, several
    under ``logs/<label>/``."""
    for i, log in enumerate(logs):
        prefix = E.log_prefix(labels[i]) if labels else ""
        frame = log.frame()
        ranges = None
        if COMMAND.name in frame.columns and DISPLACEMENT.name in frame.columns and len(frame):
            ranges = ((frame[COMMAND.name].min(), frame[COMMAND.name].max()),
                      (frame[DISPLACEMENT.name].min(), frame[DISPLACEMENT.name].max()))
        sink = SessionSink(rec, frame.columns, prefix=prefix, units=log.units(), ranges=ranges,
                           tracks=log.session.get("tracks", DISPLACEMENT.name))
        sink.metadata(log.session, log.end)
        sink.block({name: frame[name].to_numpy() for name in frame.columns})

"""Every default layout, in one place. Views name entity paths through `entities` only."""

from __future__ import annotations

import rerun.blueprint as rrb

from workbench.signals import COMMAND, DISPLACEMENT, REFERENCE, TRUE_DISPLACEMENT
from workbench.viz import entities as E

TRAIL_S = 0.5  # the hysteresis view shows the loop over the last TRAIL_S seconds
LOOP_BOUNDS = rrb.VisualBounds2D(x_range=[-0.05, 1.05], y_range=[-1.05, 0.05])  # see session


def _trailing() -> rrb.VisibleTimeRange:
    return rrb.VisibleTimeRange(E.TIMELINE,
                                start=rrb.TimeRangeBoundary.cursor_relative(seconds=-TRAIL_S),
                                end=rrb.TimeRangeBoundary.cursor_relative())


def session(names: list[str], prefix: str = "", tracks: str = DISPLACEMENT.name
            ) -> rrb.Blueprint:
    """One session: tracking signals, error, command, controller internals, loop, metadata.
    ``tracks`` is the channel the reference is for: the end-effector of a stick–slip stage
    is drawn with the stack's displacement, so the slips show between them."""
    shown = (REFERENCE.name, tracks, f"true_{tracks}", DISPLACEMENT.name, TRUE_DISPLACEMENT.name)
    tracking = [E.channel_path(c, prefix) for c in dict.fromkeys(shown) if c in names]
    left = [rrb.TimeSeriesView(name="reference and displacement", origin="/",
                               contents=[f"/{p}" for p in tracking])]
    if E.has_reference(names):
        left.append(rrb.TimeSeriesView(name="error r − y", origin="/",
                                       contents=[f"/{E.derived_path(E.ERROR, prefix)}"]))
    left.append(rrb.TimeSeriesView(name="command", origin="/",
                                   contents=[f"/{E.channel_path(COMMAND, prefix)}"]))
    others = [n for n in E.plotted(names) if n not in (*shown, COMMAND.name)
              and not n.startswith(E.CONTROLLER_PREFIX)]
    tabs = []
    if any(n.startswith(E.CONTROLLER_PREFIX) for n in names):
        compute = f"/{E.channel_path(E.COMPUTE, prefix)}"
        tabs.append(rrb.TimeSeriesView(name="controller internals", origin="/", contents=[
            f"+ /{prefix}controller/**", f"- {compute}", f"- /{prefix}controller/horizon_*"]))
        if any(n.startswith(f"{E.CONTROLLER_PREFIX}horizon_") for n in names):
            tabs.append(rrb.TimeSeriesView(
                name="predicted horizon ŷ(k+j) vs reference", origin="/",
                contents=[f"/{prefix}controller/horizon_*",
                          f"/{E.channel_path(REFERENCE, prefix)}"]))
        tabs.append(rrb.TimeSeriesView(name="step time", origin="/", contents=[compute]))
    if others:
        tabs.append(rrb.TimeSeriesView(name="other states", origin="/", contents=[
            f"/{E.channel_path(n, prefix)}" for n in others]))
    if tabs:
        left.append(rrb.Tabs(*tabs))
    right = rrb.Vertical(
        rrb.Spatial2DView(name=f"hysteresis loop, last {TRAIL_S:g} s (x: command, y: "
                               "displacement, each over its logged range)",
                          origin=f"/{prefix}{E.LOOP}", visual_bounds=LOOP_BOUNDS,
                          time_ranges=_trailing()),
        rrb.TextDocumentView(name="session", origin=f"/{prefix}{E.METADATA}"),
        row_shares=[3, 2])
    return rrb.Blueprint(rrb.Horizontal(rrb.Vertical(*left), right, column_shares=[3, 2]),
                         rrb.TimePanel(timeline=E.TIMELINE, state="collapsed"),
                         collapse_panels=True)


def side_by_side(labels: list[str], names: list[str]) -> rrb.Blueprint:
    """Several logs (PID vs NMPC on one reference): each signal compared across logs."""
    prefixes = [E.log_prefix(label) for label in labels]
    views = [rrb.TimeSeriesView(name="reference and displacement", origin="/", contents=[
        f"/{E.channel_path(REFERENCE, p)}" for p in prefixes[:1]] + [
        f"/{E.channel_path(DISPLACEMENT, p)}" for p in prefixes])]
    if E.has_reference(names):
        views.append(rrb.TimeSeriesView(name="error r − y", origin="/", contents=[
            f"/{E.derived_path(E.ERROR, p)}" for p in prefixes]))
    views.append(rrb.TimeSeriesView(name="command", origin="/", contents=[
        f"/{E.channel_path(COMMAND, p)}" for p in prefixes]))
    loops = [rrb.Spatial2DView(name=f"loop: {label}", origin=f"/{p}{E.LOOP}",
                               visual_bounds=LOOP_BOUNDS, time_ranges=_trailing())
             for label, p in zip(labels, prefixes)]
    texts = [rrb.TextDocumentView(name=label, origin=f"/{p}{E.METADATA}")
             for label, p in zip(labels, prefixes)]
    return rrb.Blueprint(rrb.Horizontal(rrb.Vertical(*views), rrb.Vertical(
        rrb.Horizontal(*loops), rrb.Tabs(*texts)), column_shares=[3, 2]),
        rrb.TimePanel(timeline=E.TIMELINE), collapse_panels=False)


def model(has_one_step: bool = True) -> rrb.Blueprint:
    """A model on its data: measured vs free run (and one step), errors, training losses."""
    views = [rrb.TimeSeriesView(name="measured vs free run", origin="/model/output"),
             rrb.TimeSeriesView(name="errors", origin="/model/error")]
    return rrb.Blueprint(rrb.Horizontal(
        rrb.Vertical(*views),
        rrb.Vertical(rrb.TimeSeriesView(name="training", origin="/training"),
                     rrb.TextDocumentView(name="model", origin="/model/metadata")),
        column_shares=[3, 2]), rrb.TimePanel(timeline=E.TIMELINE), collapse_panels=False)


def training() -> rrb.Blueprint:
    return rrb.Blueprint(rrb.Vertical(
        rrb.TimeSeriesView(name="training and validation loss", origin="/training"),
        rrb.TextLogView(name="stages", origin="/training/stage"), row_shares=[4, 1]),
        rrb.TimePanel(timeline="iteration"), collapse_panels=False)


def dataset(splits: tuple[str, ...]) -> rrb.Blueprint:
    """Each split's displacement and command, every segment on its own log's clock."""
    views = [rrb.TimeSeriesView(name=f"{split}: displacement and command", origin="/",
                                contents=[f"/splits/{split}/*/signals/{DISPLACEMENT.name}",
                                          f"/splits/{split}/*/signals/{COMMAND.name}"])
             for split in splits]
    return rrb.Blueprint(rrb.Horizontal(rrb.Vertical(*views),
                                        rrb.TextDocumentView(name="manifest",
                                                             origin=f"/{E.METADATA}"),
                                        column_shares=[3, 2]),
                         rrb.TimePanel(timeline=E.TIMELINE, state="collapsed"),
                         collapse_panels=True)

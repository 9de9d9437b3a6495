"""A dataset version in Rerun: every segment of every split on the session clock of the log
it was cut from, under ``splits/<split>/<n>/``, and the manifest as a page."""

from __future__ import annotations

import json

import numpy as np
import rerun as rr

from workbench.datasets.spec import SPLITS
from workbench.viz import entities as E
from workbench.viz.session import SessionSink


def split_prefix(split: str, index: int) -> str:
    return f"splits/{split}/{index}/"


def view_dataset(rec, ds) -> dict[str, int]:
    """Returns the number of segments per split."""
    counts = {}
    for name in SPLITS:
        split = ds.split(name)
        counts[name] = 0
        for i, seg in enumerate(split.segments()):
            signals = {c: v for c, v in seg.items() if c in ds.columns}  # not the bookkeeping
            sink = SessionSink(rec, list(signals), prefix=split_prefix(name, i),
                               units=ds.columns)
            sink.block(signals)
            counts[name] += 1
    m = ds.manifest
    text = (f"# {ds.id}\n\n{m['rate_hz']} Hz, columns "
            + ", ".join(f"{k} [{v}]" for k, v in ds.columns.items())
            + "\n\n| split | segments | rows |\n|---|---|---|\n"
            + "\n".join(f"| {s} | {counts[s]} | {ds.split(s).rows} |" for s in SPLITS)
            + f"\n\n```json\n{json.dumps(m, indent=1, default=str)[:20000]}\n```")
    rec.send_columns(E.METADATA, indexes=[rr.TimeColumn(E.TIMELINE,
                                                        duration=np.zeros(1, "timedelta64[ns]"))],
                     columns=rr.TextDocument.columns(text=[text],
                                                     media_type=[rr.MediaType.MARKDOWN]))
    return counts

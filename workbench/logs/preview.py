"""``/preview``: a low-rate, anti-aliased protobuf copy of ``/samples`` that Foxglove and Rerun
plot with no plugin.

Each message is the **mean of one preview window** (``1 / preview_hz``, 10 ms by default) of
every column, stamped with the mean ``t_ns`` of the samples it averages (the window's centre
for a uniform rate). Why a window mean rather than a causal low-pass: it is the decimator's
boxcar (a CIC filter of order 1) — its zeros sit exactly on every multiple of the preview rate,
the frequencies that would otherwise alias onto DC and the slowest bins (keeping the first
sample of each window turned a 100 Hz sine previewed at 100 Hz into a constant); it adds no
delay against the time stamp, so the preview overlays ``/samples`` in a plot; and it costs one
addition per sample and column, vectorised per block, with a state of one partial sum. Its
side lobes (−13 dB) pass some of the band between half the preview rate and the rate; the
preview is for looking, ``/samples`` is the record.

.. code-block:: proto

    message Preview { sfixed64 t_ns = 1; double command = 2; double displacement = 3; ... }

Every message has the same size (``t_ns`` fixed-width), so a block's preview messages — MCAP
Message records included — are built in one numpy structured array.
"""

from __future__ import annotations

import functools

import numpy as np
from google.protobuf import descriptor_pb2

from workbench.logs.blocks import varint

PACKAGE = "workbench"
MESSAGE = "Preview"
SCHEMA_NAME = f"{PACKAGE}.{MESSAGE}"
FIELDS_KEY = "workbench.fields"  # channel metadata: JSON {field: column name}
_F = descriptor_pb2.FieldDescriptorProto


def descriptor_set(fields: list[str]) -> bytes:
    """Serialized FileDescriptorSet of ``message Preview { sfixed64 t_ns = 1; double f = 2.. }``."""
    file = descriptor_pb2.FileDescriptorProto(name="workbench_preview.proto", package=PACKAGE,
                                              syntax="proto3")
    msg = file.message_type.add(name=MESSAGE)
    msg.field.add(name="t_ns", number=1, type=_F.TYPE_SFIXED64, label=_F.LABEL_OPTIONAL)
    for number, name in enumerate(fields, start=2):
        msg.field.add(name=name, number=number, type=_F.TYPE_DOUBLE, label=_F.LABEL_OPTIONAL)
    return descriptor_pb2.FileDescriptorSet(file=[file]).SerializeToString()


class WindowMeans:
    """Means of k columns over consecutive ``period_ns`` windows of sample time.

    `add` takes a block and returns the windows it completed; `flush` returns the last,
    partial one. The state carried between blocks is one window's partial sums.
    """

    def __init__(self, period_ns: int, k: int):
        self.period = int(period_ns)
        self._window = None  # index of the open window
        self._count = 0
        self._t_sum = 0  # sum of (t - window start), exact in int64
        self._sums = np.zeros(k)

    def add(self, t_ns: np.ndarray, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``t_ns`` (n,) int64, ``values`` (k, n); returns (m,) times and (k, m) means.

        Parameters
        ----------
        t_ns : ndarray of int64, shape (n,)
            Sample times, ns, non-decreasing and continuing the previous block's.
        values : ndarray, shape (k, n)
            The k columns' samples, each in its own unit.

        Returns
        -------
        t_ns : ndarray of int64, shape (m,)
            The mean sample time of each window completed, ns.
        means : ndarray, shape (k, m)
            Each column's mean over those windows, in its unit.
        """
        # float division: exact at every window edge for t < 2**53 ns (104 days), and an order
        # of magnitude cheaper than numpy's int64 floor division
        windows = np.floor(t_ns / self.period).astype(np.int64)
        starts = np.flatnonzero(np.diff(windows)) + 1
        starts = np.concatenate([[0], starts])
        counts = np.diff(np.append(starts, t_ns.size))
        t_sums = np.add.reduceat(t_ns - windows * self.period, starts)
        sums = np.add.reduceat(values, starts, axis=1)
        index = windows[starts]
        if self._count and self._window == index[0]:  # the block continues the open window
            counts[0] += self._count
            t_sums[0] += self._t_sum
            sums[:, 0] += self._sums
            carried = None
        else:
            carried = self.flush()
        self._window, self._count = int(index[-1]), int(counts[-1])
        self._t_sum, self._sums = int(t_sums[-1]), sums[:, -1].copy()
        t = index[:-1] * self.period + t_sums[:-1] // counts[:-1]
        means = sums[:, :-1] / counts[:-1]
        if carried is not None and carried[0].size:
            t = np.concatenate([carried[0], t])
            means = np.concatenate([carried[1], means], axis=1)
        return t, means

    def flush(self) -> tuple[np.ndarray, np.ndarray]:
        """The open window's mean (if any), closing it."""
        if not self._count:
            return np.empty(0, np.int64), np.empty((self._sums.size, 0))
        t = np.array([self._window * self.period + self._t_sum // self._count], np.int64)
        means = (self._sums / self._count)[:, None]
        self._count, self._t_sum, self._sums = 0, 0, np.zeros_like(self._sums)
        return t, means


class Pending:
    """Samples queued for `WindowMeans.add`, copied into one preallocated buffer: the caller's
    block arrays may be reused once ``write`` returns, and a list of copies joined per batch
    cost twice the allocations."""

    def __init__(self, k: int, capacity: int):
        self.capacity, self.count = capacity, 0
        self._t = np.empty(capacity, np.int64)
        self._values = np.empty((k, capacity))

    def append(self, t_ns: np.ndarray, columns: list) -> None:
        """Queue ``t_ns`` (n,) and the k ``columns`` (each (n,)); n ≤ capacity − count."""
        end = self.count + t_ns.size
        self._t[self.count:end] = t_ns
        for row, column in zip(self._values, columns):
            row[self.count:end] = column
        self.count = end

    def take(self) -> tuple[np.ndarray, np.ndarray]:
        """The queued samples, (n,) times and (k, n) values — views, valid until the next
        `append` — and an empty queue."""
        n, self.count = self.count, 0
        return self._t[:n], self._values[:, :n]


@functools.lru_cache(maxsize=16)
def message_dtype(k: int) -> np.dtype:
    """One MCAP Message record holding one Preview message of k values, field by field."""
    spec = [("opcode", "u1"), ("length", "<u8"), ("channel", "<u2"), ("sequence", "<u4"),
            ("log_time", "<u8"), ("publish_time", "<u8"), ("tag_t", "u1"), ("t_ns", "<i8")]
    for i in range(k):
        tag = varint(((i + 2) << 3) | 1)  # field i+2, wire type 1 (64-bit)
        spec += [(f"tag{i}_{j}", "u1") for j in range(len(tag))] + [(f"v{i}", "<f8")]
    return np.dtype(spec)


def records(channel_id: int, t_ns: np.ndarray, means: np.ndarray) -> tuple[bytes, np.ndarray]:
    """MCAP Message records for m preview messages: their bytes and where each starts.

    Parameters
    ----------
    channel_id : int
        The ``/preview`` channel.
    t_ns : ndarray of int64, shape (m,)
        Each message's time stamp (log and publish time), ns.
    means : ndarray, shape (k, m)
        The k values of each message (`WindowMeans.add`).

    Returns
    -------
    records : bytes
        The m records, concatenated.
    offsets : ndarray of uint64, shape (m,)
        Where each record starts in ``records``, bytes.
    """
    k, m = means.shape
    dt = message_dtype(k)
    out = np.zeros(m, dtype=dt)
    out["opcode"] = 0x05
    out["length"] = dt.itemsize - 9  # the record body: everything after opcode and length
    out["channel"] = channel_id
    out["log_time"] = out["publish_time"] = t_ns
    out["tag_t"] = (1 << 3) | 1
    out["t_ns"] = t_ns
    for i in range(k):
        for j, byte in enumerate(varint(((i + 2) << 3) | 1)):
            out[f"tag{i}_{j}"] = byte
        out[f"v{i}"] = means[i]
    return out.tobytes(), np.arange(m, dtype=np.uint64) * dt.itemsize

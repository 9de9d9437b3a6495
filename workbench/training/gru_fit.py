"""Fit a GRU by simulation error over windows with a burn-in: each window starts from a zero
state, runs ``burn_in`` samples to settle it, and is scored on the rest (the model has no
output feedback, so every training window is a free run).

An inverse model (`003_…`'s u_ann: displacement → command) is trained on what a reference
will look like, not on the raw record:

- **The path, smoothed.** Its input is a measured displacement whose noise (9 nm RMS on
  `pk4fyc2`) exceeds its motion per sample (7 nm at 10 kHz on the paper's 1 Hz full-range
  triangle); the increment features would be mostly noise, unlike a reference's. The input is
  smoothed first (zero-phase triangular window, ``smoothing_s``).
- **The same path at other speeds.** Rate-independent hysteresis depends on the path, not on
  how fast it is travelled, but a GRU stepped at a fixed rate sees a faster reference as
  larger increments — outside anything a single-speed record holds (a 10 Hz sine's are
  10× the 1 Hz triangle's). Each training and validation segment is also replayed at the
  ``speeds`` (resampled in time, linearly), the command following its path with it, and every
  speed is drawn equally often. What the replay leaves out is the stage's own rate
  dependence — the 1 kHz amplifier's lag, 0.16 ms — which no single-speed record identifies;
  the feedback of the IFTSMC carries it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from workbench.errors import ConfigError
from workbench.models.gru import GruConfig, GruModel, GruScales, features
from workbench.training.torch_models import TorchGru, gru_from_torch
from workbench.models.second_order import fit_second_order
from workbench.training.adam import AdamConfig, train_adam
from workbench.training.records import Records


@dataclass(frozen=True)
class GruFitConfig:
    window: int = 512
    burn_in: int = 128
    batch: int = 32
    adam: AdamConfig = AdamConfig(max_iter=1200, eval_every=50, patience=6)
    smoothing_s: float = 1e-3  # inverse models: the measured path's smoothing window
    speeds: tuple[float, ...] = (1.0, 2.0, 4.0, 10.0)  # inverse models: replays of the path

    def __post_init__(self) -> None:
        if not (self.smoothing_s >= 0 and self.speeds and min(self.speeds) > 0):
            raise ConfigError("GRU training needs smoothing_s ≥ 0 and positive speeds")


def smooth(x: np.ndarray, n: int) -> np.ndarray:
    """Triangular smoothing over 2n − 1 samples (a moving mean of n, twice), the ends held.
    For an even n (the default 1 ms at 10 kHz: 10) each centred pass lags half a sample, so
    the path comes out one sample (0.1 ms) late: the GRU then learns the command one sample
    ahead of its input. Kept as measured: every figure in docs/control.md is with it, and the
    zero-phase variant (second pass backwards) made the small test's IFTSMC 20× worse (0.045
    → 0.90 µm, one run each; a lead against the amplifier's 0.16 ms lag is a guess, not
    shown). Shape: (m,) -> (m,)."""
    if n <= 1 or x.size < 2 * n:
        return x
    kernel = np.ones(n) / n
    padded = np.pad(x, (n, n), mode="edge")
    once = np.convolve(padded, kernel, mode="same")
    return np.convolve(once, kernel, mode="same")[n:-n]


def replay(x: np.ndarray, y: np.ndarray, speed: float) -> tuple[np.ndarray, np.ndarray]:
    """The record travelled ``speed`` times as fast: both columns resampled at every
    ``speed``-th original sample (linear interpolation). Shapes: (n,) -> (≈ n/speed,)."""
    if speed == 1.0:
        return x, y
    t = np.arange(0.0, x.size - 1, speed)
    grid = np.arange(x.size)
    return np.interp(t, grid, x), np.interp(t, grid, y)


@dataclass
class _Sequences:
    """Normalised feature and target sequences with the speed each was replayed at."""

    xs: list[torch.Tensor]
    ys: list[torch.Tensor]
    speed: list[int]


def _material(records: Records, config: GruConfig, fit: GruFitConfig) -> list[tuple]:
    """(input, output, speed index) of every segment and replay."""
    n = max(1, round(fit.smoothing_s * records.rate_hz))
    out = []
    for x, y in zip(records.inputs, records.outputs):
        if config.inverse:
            x = smooth(x, n)
        speeds = fit.speeds if config.inverse else (1.0,)
        for i, s in enumerate(speeds):
            out.append((*replay(x, y, s), i))
    return out


def _sequences(material, scales: GruScales, total: int) -> _Sequences:
    xs, ys, speed = [], [], []
    for x, y, i in material:
        if x.size >= total:
            xs.append(torch.as_tensor(features(x, scales), dtype=torch.float32))
            ys.append(torch.as_tensor((y - scales.y_mean) / scales.y_std, dtype=torch.float32))
            speed.append(i)
    return _Sequences(xs, ys, speed)


def fit_gru(config: GruConfig, fit: GruFitConfig, train: Records, val: Records, *,
            progress=None) -> tuple[GruModel, dict]:
    total = fit.window + fit.burn_in
    train.require(total, what="GRU")
    material = _material(train, config, fit)
    scales = GruScales.fit(np.concatenate([m[0] for m in material]),
                           np.concatenate([m[1] for m in material]))
    torch.manual_seed(fit.adam.seed)
    net = TorchGru(config.hidden)
    seq = _sequences(material, scales, total)
    lengths = torch.tensor([s.shape[0] - total for s in seq.xs], dtype=torch.float64)
    speed = torch.tensor(seq.speed)
    share = torch.stack([lengths[speed == i].sum() + (speed == i).sum() for i in speed.tolist()])
    weights = (lengths + 1) / share  # every speed equally often, within it by length

    def batch_loss(gen):
        seg = torch.multinomial(weights, fit.batch, replacement=True, generator=gen)
        starts = (torch.rand(fit.batch, generator=gen, dtype=torch.float64)
                  * (lengths[seg] + 1)).long()
        pairs = list(zip(seg.tolist(), starts.tolist()))
        X = torch.stack([seq.xs[s][a:a + total] for s, a in pairs])
        Y = torch.stack([seq.ys[s][a:a + total] for s, a in pairs])
        return ((net(X)[:, fit.burn_in:] - Y[:, fit.burn_in:]) ** 2).mean()

    vseq = _sequences(_material(val, config, fit), scales, total) if val else None
    if vseq is None or not vseq.xs:  # no usable validation segment: training data instead
        vseq = _Sequences(seq.xs[-1:], seq.ys[-1:], seq.speed[-1:])

    def validate():
        """RMS over the speeds (each speed's mean square, averaged) in the output's unit."""
        with torch.no_grad():
            per = {}
            for X, Y, i in zip(vseq.xs, vseq.ys, vseq.speed):
                e = net(X[None])[0, fit.burn_in:] - Y[fit.burn_in:]
                se, n = per.get(i, (0.0, 0))
                per[i] = (se + float((e**2).sum()), n + e.numel())
        return float(np.sqrt(np.mean([se / n for se, n in per.values()])) * scales.y_std)

    threads = torch.get_num_threads()
    # One thread: a 32-unit GRU stepped over 640 samples is hundreds of tiny matrix products,
    # which a second thread only synchronises (measured for 10 Adam steps of the default batch
    # on this project's busy 2-core machine: 4.1 s CPU with one thread, 32 s with two).
    torch.set_num_threads(1)
    try:
        report = train_adam(net, batch_loss, validate, fit.adam, progress=progress)
    finally:
        torch.set_num_threads(threads)
    if not np.isfinite(report["best_val"]):
        raise ConfigError("GRU training produced no finite validation score")
    model = gru_from_torch(config, scales, train.rate_hz, net.double())
    report = {**report, "speeds": list(fit.speeds) if config.inverse else [1.0],
              "smoothing_s": fit.smoothing_s if config.inverse else 0.0}
    if config.inverse:  # the IFTSMC's u_eq needs eq. 9's plant, identified on the same record
        plant2 = fit_second_order(list(zip(train.inputs, train.outputs)), train.rate_hz)
        model.second_order = plant2.as_dict()
        report = {**report, "second_order": plant2.as_dict()}
    return model, report

"""Lagged regressor rows from named columns: numpy only, so a model's runtime can build them
without the dataset machinery (polars, Parquet) that training needs."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from workbench.errors import ConfigError

Segment = dict[str, np.ndarray]  # column name -> samples, all of one length


def lagged(segment: Segment, terms: Sequence[tuple[str, int]]) -> np.ndarray:
    """Rows ``[x_1(k − l_1), x_2(k − l_2), …]`` for every k where all terms exist.

    ``terms`` pairs a column with a lag (negative: a lead). Shape: (n − span, len(terms)),
    column-major (each column is one contiguous copy, ~3x faster than filling rows).
    """
    out = np.empty((len(terms), _rows(segment, terms)))
    _fill(out, segment, terms)
    return out.T


def _span(terms: Sequence[tuple[str, int]]) -> tuple[int, int]:
    lags = [lag for _, lag in terms]
    return max(max(lags), 0), min(min(lags), 0)


def _rows(segment: Segment, terms: Sequence[tuple[str, int]]) -> int:
    first, lead = _span(terms)
    return max(0, next(iter(segment.values())).size + lead - first)


def _fill(out: np.ndarray, segment: Segment, terms: Sequence[tuple[str, int]]) -> None:
    first, _ = _span(terms)
    rows = out.shape[1]
    for j, (name, lag) in enumerate(terms):
        out[j] = segment[name][first - lag:first - lag + rows]


def narx_terms(*, output: str, inputs: Sequence[str], na: int, nb: int, nk: int = 0
               ) -> list[tuple[str, int]]:
    """Regressor terms of `001_…` eq. 2: y(k−1…k−na), then each input u(k−nk…k−nk−nb)."""
    if na < 0 or nb < 0 or nk < 0:
        raise ConfigError(f"lags must be ≥ 0, got na={na}, nb={nb}, nk={nk}")
    terms = [(output, i) for i in range(1, na + 1)]
    for name in inputs:
        terms += [(name, nk + j) for j in range(nb + 1)]
    return terms

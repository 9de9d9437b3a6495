"""Seeded random streams that kernels consume by index.

A stream is drawn from its generator in fixed-size blocks, so the sequence a simulator sees does
not depend on how its calls are chunked (one ``simulate`` of n samples or n ``step`` calls).
"""

from __future__ import annotations

import numpy as np

BLOCK = 16384


class RandomStreams:
    """Standard normals and uniforms [0, 1) for one simulator run.

    The kernels read ``normal[cursor[0]]`` and ``uniform[cursor[1]]`` and advance the cursor;
    `reserve` guarantees enough unread values before a call.
    """

    def __init__(self, seed: int | None):
        normal_seq, uniform_seq = np.random.SeedSequence(seed).spawn(2)
        self._normal_gen = np.random.default_rng(normal_seq)
        self._uniform_gen = np.random.default_rng(uniform_seq)
        self.normal = np.empty(0)
        self.uniform = np.empty(0)
        self.cursor = np.zeros(2, dtype=np.int64)

    def reserve(self, n_normal: int, n_uniform: int) -> None:
        """Make at least ``n_normal`` normals and ``n_uniform`` uniforms readable from the
        cursor on (drawn in blocks of `BLOCK`, so chunking does not change the sequence)."""
        normal_at, uniform_at = self.cursor.tolist()
        if (self.normal.shape[0] - normal_at >= n_normal
                and self.uniform.shape[0] - uniform_at >= n_uniform):
            return  # the common case, once per simulated step: nothing to draw
        self.normal = self._refill(self.normal, 0, n_normal, self._normal_gen.standard_normal)
        self.uniform = self._refill(self.uniform, 1, n_uniform, self._uniform_gen.random)

    def _refill(self, buffer: np.ndarray, slot: int, need: int, draw) -> np.ndarray:
        pos = int(self.cursor[slot])
        if buffer.shape[0] - pos >= need:
            return buffer
        parts = [buffer[pos:]]
        have = buffer.shape[0] - pos
        while have < need:
            parts.append(draw(BLOCK))
            have += BLOCK
        self.cursor[slot] = 0
        return np.concatenate(parts)

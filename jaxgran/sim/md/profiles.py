"""The MD's profiles, summed over the samples by both engines: radial ones around the tracers
and reference gas particles (:class:`Cloud`), and ones in y between walls (:class:`Column`)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import jax
import jax.numpy as jnp

if TYPE_CHECKING:
    from .state import Config

__all__ = ["COLUMN_FIELDS", "Cloud", "Column"]


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class Cloud:
    """Radial profiles of the gas around the centres of two kinds, 0: the tracers, 1: the
    reference gas particles (:attr:`Config.cloud_centres`), summed over the centres of each
    kind and over the samples taken (one per time origin): gas particles at a distance in bin
    k, [k w, (k+1) w) with w = :attr:`Config.cloud_width` (minimum image), and their Σ v²."""

    samples: jax.Array
    counts: jax.Array  # (2, cloud_bins)
    v2: jax.Array  # (2, cloud_bins)

    @classmethod
    def empty(cls, config: Config, dtype=None) -> Cloud:
        zeros = jnp.zeros((2, config.cloud_bins), dtype)
        return cls(jnp.zeros((), dtype), zeros, zeros)

    def record(self, tick, histogram, config: Config) -> Cloud:
        """Add ``histogram`` (2 kinds, 2: counts and Σ v², bins) if ``tick`` starts a time
        origin (both engines compute it only then)."""
        on = config.is_origin(tick).astype(self.counts.dtype)
        return Cloud(self.samples + on, self.counts + on * histogram[:, 0],
                     self.v2 + on * histogram[:, 1])  # fmt: skip


COLUMN_FIELDS = ("n", "n0", "v2", "v2_0", "v4")  # the rows of a Column histogram


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class Column:
    """Profiles in y between walls (``Config.walls``): in each of ``column_bins`` bins of
    height L/column_bins, the gas and tracer particles, their Σ v² and the gas's Σ v⁴
    (:data:`COLUMN_FIELDS`), summed over the samples in ``column_blocks`` consecutive blocks
    of ``length`` samples each, for errors from blocks in time. Fixed memory whatever the run
    length: when the blocks are full, neighbours merge in pairs and ``length`` doubles
    (blocks 0 … ⌊samples/length⌋ − 1 are full, the next one partly)."""

    length: jax.Array  # samples per block
    samples: jax.Array
    sums: jax.Array  # (column_blocks, 5, column_bins)

    @classmethod
    def empty(cls, config: Config, dtype=None) -> Column:
        shape = (config.column_blocks, len(COLUMN_FIELDS), config.column_bins)
        return cls(jnp.ones((), jnp.int32), jnp.zeros((), jnp.int32), jnp.zeros(shape, dtype))

    def record(self, histogram) -> Column:
        """Add the histogram of one sample (5, column_bins) to its block."""
        K = self.sums.shape[0]
        full = self.samples // self.length >= K
        merged = self.sums.reshape(K // 2, 2, *self.sums.shape[1:]).sum(axis=1)
        merged = jnp.concatenate([merged, jnp.zeros_like(merged)])
        length = jnp.where(full, 2 * self.length, self.length)
        sums = jnp.where(full, merged, self.sums)
        sums = sums.at[self.samples // length].add(histogram)
        return Column(length, self.samples + 1, sums)

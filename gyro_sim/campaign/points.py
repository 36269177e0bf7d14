"""The points a campaign stands for, made one at a time (pure).

A campaign's size is known from its axes alone (:func:`size`: the product of
the grid axes' lengths times the Monte Carlo count), so a campaign too large
for the machine is refused before anything is built.  Below that, nothing
here holds more than one point and a chunk of draws per random axis:

* a grid axis gives its ``i``-th value on demand (:meth:`Axis.value`; a
  ``linspace`` value is computed as :func:`numpy.linspace` computes it, bit
  for bit), and :func:`grid_combos` walks their cartesian product in
  :func:`itertools.product`'s order without making tuples of the axes;
* the random axes draw from one ``numpy.random.default_rng(seed)``: per random
  axis in file order, one array of shape (grid points, count) in C order, so
  the ``k``-th point's draw is the ``k``-th value of that axis's stream.
  :class:`Draws` runs through the streams once in chunks, keeping where each
  axis's stream starts (the bit generator's state), and replays each as an
  iterator; drawing a stream in chunks gives the values one call would.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable, Dict, Iterator, List, Optional, Sequence, Tuple

import numpy as np

__all__ = ["Axis", "Draws", "size", "grid_combos", "strides", "CHUNK", "GRID_KINDS", "RANDOM_KINDS"]

GRID_KINDS = ("linspace", "list")
RANDOM_KINDS = ("uniform", "normal")
#: draws made at once per random axis: what a stream holds in memory
CHUNK = 4096


@dataclass(frozen=True)
class Axis:
    """One swept parameter: a grid (``list``: ``values``; ``linspace``: ``args`` = (start, stop) and ``n``
    values) or a random draw (``args``: uniform (low, high), normal (mean, standard deviation)).

    ``convert``: how a linspace value becomes the parameter's value (integral floats of an
    integer parameter become ints)."""

    name: str
    kind: str
    values: Tuple[Any, ...] = ()
    args: Tuple[float, float] = (0.0, 0.0)
    n: int = 0
    convert: Callable[[float], Any] = float

    @property
    def random(self) -> bool:
        return self.kind in RANDOM_KINDS

    @property
    def length(self) -> int:
        """Values of a grid axis (a random axis has none of its own)."""
        return self.n if self.kind == "linspace" else len(self.values)

    def value(self, i: int) -> Any:
        """The ``i``-th value of a grid axis; a linspace's as ``numpy.linspace(start, stop, n)[i]``."""
        if self.kind != "linspace":
            return self.values[i]
        start, stop = self.args
        div = self.n - 1
        if div > 0 and i == div:
            return self.convert(float(stop))  # numpy sets the endpoint exactly
        delta = stop - start
        if div == 0:
            return self.convert(i * delta + start)
        step = delta / div
        # numpy's arange(n) * step + start, or (arange(n) / div) * delta + start where step underflows to 0
        return self.convert(i * step + start if step != 0 else (i / div) * delta + start)

    def grid_values(self) -> Iterator[Any]:
        return (self.value(i) for i in range(self.length))

    def to_json(self) -> Dict[str, Any]:
        """As a results table's metadata carries it: every grid value listed (``gyro_plot sweep`` reads them)."""
        args = [0.0, 0.0] if self.kind == "linspace" else list(self.args)
        return {"name": self.name, "kind": self.kind, "values": list(self.grid_values()), "args": args}


def size(grid: Sequence[Axis], count: int) -> int:
    """Points of a campaign: the product of the grid axes' lengths, times the draws per grid point."""
    return math.prod(a.length for a in grid) * max(1, count)


def strides(grid: Sequence[Axis], count: int) -> List[int]:
    """Points between consecutive values of each grid axis (the last axis varies fastest, then the draws)."""
    out, step = [], max(1, count)
    for a in reversed(grid):
        out.append(step)
        step *= a.length
    return out[::-1]


def grid_combos(grid: Sequence[Axis]) -> Iterator[Tuple[Any, ...]]:
    """The cartesian product of the grid axes' values, last axis fastest (``itertools.product``'s
    order), one combination at a time; no axis is listed (product would make a tuple of each)."""
    lengths = [a.length for a in grid]
    if any(n == 0 for n in lengths):
        return
    idx = [0] * len(grid)
    current = [a.value(0) for a in grid]
    while True:
        yield tuple(current)
        k = len(grid) - 1
        while k >= 0:
            idx[k] += 1
            if idx[k] < lengths[k]:
                current[k] = grid[k].value(idx[k])
                break
            idx[k] = 0
            current[k] = grid[k].value(0)
            k -= 1
        if k < 0:
            return


def _draw(gen: np.random.Generator, axis: Axis, n: int) -> np.ndarray:
    lo, hi = axis.args
    return gen.uniform(lo, hi, n) if axis.kind == "uniform" else gen.normal(lo, hi, n)


class Draws:
    """The random axes' draws for ``total`` points, one stream per axis, replayable in chunks.

    ``check(k, start, chunk)`` sees every chunk of axis ``k`` once, at construction
    (``start``: the point index of its first value): the campaign's range checks."""

    def __init__(self, axes: Sequence[Axis], seed: Optional[int], total: int,
                 check: Optional[Callable[[int, int, np.ndarray], None]] = None):
        self.axes, self.total = tuple(axes), total
        gen = np.random.default_rng(seed)
        self._starts: List[Dict[str, Any]] = []
        for k, axis in enumerate(self.axes):
            self._starts.append(gen.bit_generator.state)
            # the next axis's array starts where this one's ends: draw it through (a normal
            # draw takes a varying number of the generator's outputs, so no jump will do)
            for start in range(0, total, CHUNK):
                chunk = _draw(gen, axis, min(CHUNK, total - start))
                if check is not None:
                    check(k, start, chunk)

    def stream(self, k: int, start: int = 0) -> Iterator[float]:
        """Axis ``k``'s draws from point ``start`` on."""
        gen = np.random.Generator(np.random.PCG64())
        gen.bit_generator.state = self._starts[k]
        axis = self.axes[k]
        for first in range(0, self.total, CHUNK):
            n = min(CHUNK, self.total - first)
            chunk = _draw(gen, axis, n)
            if first + n <= start:
                continue
            for x in chunk[max(0, start - first):].tolist():
                yield float(x)

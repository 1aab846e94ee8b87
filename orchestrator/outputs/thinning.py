"""Event series thinned for the recording: at most about MOST_POINTS points per series, whatever the
number of broadcasts (pure).

A run whose agents broadcast at nearly every sample (the formation: 1.5 million broadcasts in 100 s)
drew one point per broadcast in three series (the cumulative count, the raster, the intervals): 63 MB
of run.rrd, which Rerun's web viewer could not open. The recording now cuts the run into at most
MOST_POINTS bins of whole samples and keeps, per bin and sender, what a figure of that width can show:
the raster's first event; the intervals' smallest and largest (one when they are equal); the cumulative count's value at the
last event. A run with fewer samples than MOST_POINTS has bins of one sample: nothing is thinned.
results.json, events.csv and the report keep every event.
"""
from __future__ import annotations

import numpy as np

MOST_POINTS = 20_000  # bins of the run; a series keeps at most about this many points per sender (twice for intervals)


def bin_width(n_samples: int, most: int | None = None) -> int:
    """Samples per bin: 1 up to `most` (MOST_POINTS) samples, then the fewest that make at most `most` bins."""
    return max(1, -(-int(n_samples) // (MOST_POINTS if most is None else most)))


def cumulative(samples: np.ndarray, width: int) -> tuple[np.ndarray, np.ndarray]:
    """(samples, count so far) of the cumulative broadcast count, sorted `samples`: each bin's last event
    with the count up to and including it (every event when `width` is 1)."""
    if width <= 1 or not len(samples):
        return samples, np.arange(1, len(samples) + 1, dtype=float)
    last = np.r_[samples[1:] // width != samples[:-1] // width, True]
    return samples[last], (np.flatnonzero(last) + 1).astype(float)


def raster(senders: np.ndarray, samples: np.ndarray, width: int) -> np.ndarray:
    """Indices of the events the raster keeps: each sender's first event in each bin (every event when
    `width` is 1), in the order of the input."""
    if width <= 1 or not len(samples):
        return np.arange(len(samples))
    order = np.lexsort((samples, senders))
    s, b = senders[order], samples[order] // width
    first = np.r_[True, (s[1:] != s[:-1]) | (b[1:] != b[:-1])]
    return np.sort(order[first])


def intervals(senders: np.ndarray, samples: np.ndarray, gaps: np.ndarray, width: int) -> np.ndarray:
    """Indices of the intervals kept: per sender and bin, the smallest and the largest (every interval when
    `width` is 1), in the order of the input. `samples[k]` is when interval `gaps[k]` ended."""
    if width <= 1 or not len(samples):
        return np.arange(len(samples))
    b = samples // width
    smallest = np.lexsort((gaps, b, senders))  # within (sender, bin): ascending gaps
    s, bb = senders[smallest], b[smallest]
    starts = np.r_[True, (s[1:] != s[:-1]) | (bb[1:] != bb[:-1])]
    ends = np.r_[starts[1:], True]
    lows, highs = smallest[starts], smallest[ends]
    return np.unique(np.r_[lows, highs[gaps[highs] != gaps[lows]]])  # one point where the bin's intervals are all equal

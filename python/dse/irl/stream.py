"""Training data streamed from the buffer (issue 16, ``TrainConfig.stream_mb``): a split cut
into windows of whole drives, each at most ``max_bytes`` once in memory, read one at a time.

A window holds whole drives, so everything a model reads across cycles stays inside it: the
predecessor links of the encoders and PILIRL's online pass run as they do on the whole split,
and a window's scores are those cycles' scores of the in-memory path. The split-wide statistics
are sums over the windows (:meth:`CycleStream.feature_scale`, :meth:`CycleStream.action_scale`),
an epoch visits the windows in a seeded order and shuffles the cycles within each
(:func:`dse.irl.epochs.run_epoch`), and the metrics are means over every window's target cycles
(:func:`dse.irl.selection.evaluate_split`). With one window (a cap above the split) training is
the in-memory training, number for number (the tests check it).

What one window costs in memory is counted from its tensors (:func:`data_bytes`);
``CycleStream.peak_bytes`` is the largest so far, never above the window cap (a drive larger
than it is refused by name). The stream's windows in memory at once are counted too
(``CycleStream.live_peak``): every reader of a stream drops a window before the next is read,
so one window is alive at a time and the cap bounds the stream's data. With ``read_ahead`` the
next window is read on a background thread while the current one is used (zarr's decompression
runs outside the GIL): two windows are alive, each cut at half the cap, so the cap still bounds
them. The transient read buffers of :func:`dse.irl.data.load_cycles` (``READ_CHUNK`` cycles)
come on top.
"""

from __future__ import annotations

import threading
import weakref
from collections.abc import Iterator, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch

from dse.data.buffer import Buffer
from dse.irl.data import (
    CycleData,
    _order,
    _split_positions,
    action_scale_from_sums,
    action_sums,
    load_cycles,
    no_demonstration_error,
)
from dse.irl.maths import NUM_ACTIONS, NUM_FEATURES, FeatureScale

__all__ = ["CycleStream", "cycle_bytes", "data_bytes", "open_stream"]

_READER = "dse-stream-read"  # the read-ahead thread's name

# Bytes per cycle of the per-cycle fields of CycleData (demo_index ... situation_hindsight: 9
# int64 / float64 tensors and the target flag), beside its per-policy tensors.
_PER_CYCLE_BYTES = 9 * 8 + 1


def cycle_bytes(policies: int, subset: int | None) -> int:
    """Bytes one cycle takes in a :class:`CycleData` of ``policies`` policies (and the encoder
    subset of ``subset``): features float32 (P, 15), valid bool and distance float32 (P,), the
    subset's features, actions and valid flags, and the per-cycle fields."""
    per_policy = policies * (NUM_FEATURES * 4 + 1 + 4)
    per_subset = (subset or 0) * (NUM_FEATURES * 4 + NUM_ACTIONS * 4 + 1)
    return per_policy + per_subset + _PER_CYCLE_BYTES


def _fixed_bytes(subset: int | None) -> int:
    """Bytes of a :class:`CycleData` that do not grow with its cycles (``enc_index``)."""
    return (subset or 0) * 8


def data_bytes(data: CycleData) -> int:
    """The bytes of every tensor a :class:`CycleData` holds."""
    total = 0
    for value in vars(data).values():
        if isinstance(value, torch.Tensor):
            total += value.element_size() * value.nelement()
    return total


@dataclass
class CycleStream:
    """One split of a buffer as windows of whole drives (:func:`open_stream`). ``windows[k]``
    the buffer positions of window k, in (drive, time) order: their concatenation is the
    order of the in-memory :class:`CycleData`."""

    buffer: Buffer
    split: str
    windows: list[np.ndarray]
    max_bytes: int  # of one window: the cap, or half of it with read_ahead
    load_kw: dict[str, Any]
    policies: int
    read_ahead: bool = False
    peak_bytes: int = 0
    live_peak: int = 0  # the most windows alive at once: 1 by design, 2 with read_ahead
    background_reads: int = 0  # windows read on the read-ahead thread
    _live: int = field(default=0, repr=False, compare=False)
    _lock: threading.Lock = field(default_factory=threading.Lock, repr=False, compare=False)
    # One pass's results (_pass): per-window target counts, the feature scale's sums and the
    # action scale's (None without the encoder subset).
    _summary: tuple[list[int], torch.Tensor, int, tuple[Any, ...] | None] | None = field(
        default=None, repr=False
    )

    def __len__(self) -> int:
        return int(sum(len(w) for w in self.windows))

    def meta(self) -> dict[str, Any]:
        """What a run records about the stream: its windows, the window cap, the largest window
        read, read-ahead and the most windows alive at once."""
        return {
            "windows": len(self.windows),
            "max_bytes": self.max_bytes,
            "peak_bytes": self.peak_bytes,
            "read_ahead": self.read_ahead,
            "live_peak": self.live_peak,
        }

    def window(self, k: int) -> CycleData:
        """Window k read from the buffer (its targets checked, :attr:`peak_bytes` updated)."""
        data = load_cycles(
            self.buffer,
            self.split,
            positions=self.windows[k],
            require_targets=False,
            **self.load_kw,
        )
        size = data_bytes(data)
        if size > self.max_bytes:  # cycle_bytes under-counts: a bug, not a user error
            raise RuntimeError(
                f"CycleStream: window {k} of split {self.split!r} holds {size} bytes, above the "
                f"cap of {self.max_bytes}"
            )
        with self._lock:
            self.peak_bytes = max(self.peak_bytes, size)
            self._live += 1
            self.live_peak = max(self.live_peak, self._live)
            if threading.current_thread().name.startswith(_READER):
                self.background_reads += 1
        weakref.finalize(data, self._release)
        return data

    def _release(self) -> None:
        with self._lock:
            self._live -= 1

    def read(self, order: Sequence[int] | None = None) -> Iterator[tuple[int, CycleData]]:
        """(k, window k) for k in ``order`` (default: all, in order). The caller drops each
        window before asking for the next (``del`` at the end of its loop body), so that one
        window is alive at a time; with :attr:`read_ahead` the next one is read on a
        background thread meanwhile."""
        ks = list(range(len(self.windows)) if order is None else order)
        if not self.read_ahead or len(ks) < 2:
            for k in ks:
                data = self.window(k)
                yield k, data
                del data
            return
        with ThreadPoolExecutor(1, thread_name_prefix=_READER) as pool:
            future = pool.submit(self.window, ks[0])
            for i, k in enumerate(ks):
                data = future.result()
                if i + 1 < len(ks):
                    future = pool.submit(self.window, ks[i + 1])
                yield k, data
                del data

    def __iter__(self) -> Iterator[CycleData]:
        for _, data in self.read():
            yield data
            del data

    def order(self, seed: int) -> list[int]:
        """The windows of an epoch in an order shuffled by ``seed`` (window 0 alone: [0])."""
        gen = torch.Generator().manual_seed(seed)
        return [int(k) for k in torch.randperm(len(self.windows), generator=gen)]

    def window_seed(self, seed: int, k: int) -> int:
        """The shuffling seed of window k's cycles in the epoch of ``seed`` (``seed`` itself for
        window 0, so that one window shuffles as the in-memory epoch does)."""
        return seed + 1_000_003 * k

    def _pass(self) -> tuple[list[int], torch.Tensor, int, tuple[Any, ...] | None]:
        """One pass, kept: the target count of every window, the feature scale's sums and
        (encoder subset loaded) the action scale's."""
        if self._summary is not None:
            return self._summary
        targets: list[int] = []
        total, count = torch.zeros(NUM_FEATURES, dtype=torch.float64), 0
        acts: tuple[Any, ...] | None = None
        for data in self:  # deleted at the end of the body: one window alive
            targets.append(int(data.target.sum()))
            t, c = FeatureScale.std_sums(data.features, data.valid)
            total, count = total + t, count + c
            if data.enc_actions is not None:
                shift = acts[1] if acts is not None else None
                n, shift, s1, s2 = action_sums(data, shift)
                acts = (
                    (n, shift, s1, s2)
                    if acts is None
                    else (acts[0] + n, shift, acts[2] + s1, acts[3] + s2)
                )
            del data
        if sum(targets) == 0:
            raise no_demonstration_error(self.buffer, self.split, len(self))
        self._summary = (targets, total, count, acts)
        return self._summary

    def checked(self) -> CycleStream:
        """The stream after one pass over it (:attr:`target_counts`, the scales' sums): a
        split without any valid demonstration is refused here, as loading it in memory would
        be (ValueError), and so is a window with non-finite features."""
        self._pass()
        return self

    @property
    def target_counts(self) -> list[int]:
        """The number of target cycles of every window (one pass over the split, kept)."""
        return self._pass()[0]

    @property
    def targets(self) -> int:
        return sum(self.target_counts)

    def feature_scale(self) -> FeatureScale:
        """:meth:`FeatureScale.from_features` of the whole split, from every window's sums."""
        _, total, count, _ = self._pass()
        return FeatureScale.from_sums(total, count)

    def action_scale(self) -> torch.Tensor:
        """:func:`dse.irl.data.action_scale` of the whole split (the encoder subset loaded)."""
        acts = self._pass()[3]
        if acts is None:
            raise ValueError("action_scale(): the data was loaded without the encoder subset")
        return action_scale_from_sums(acts[0], acts[2], acts[3])


def _drive_windows(
    buf: Buffer, positions: np.ndarray, per_cycle: int, max_bytes: int, split: str, where: str
) -> list[np.ndarray]:
    """Consecutive runs of whole drives of ``positions`` ((drive, time) order), each at most
    ``max_bytes`` at ``per_cycle`` bytes a cycle (``max_bytes`` already less the fixed bytes).
    Raises ValueError beginning ``where`` (the option that set the cap) naming a drive that
    alone exceeds the cap."""
    drive = buf.index["drive_id"][positions]
    cuts = np.flatnonzero(np.diff(drive)) + 1
    starts = np.concatenate(([0], cuts))
    ends = np.concatenate((cuts, [len(positions)]))
    fit = max_bytes // per_cycle
    windows: list[np.ndarray] = []
    lo = 0
    for a, b in zip(starts, ends, strict=True):
        if b - a > fit:
            raise ValueError(
                f"{where}: drive {int(drive[a])} of split {split!r} of buffer "
                f"{buf.root} holds {b - a} cycles ({(b - a) * per_cycle / 1e6:.1f} MB), more "
                f"than a window of {max_bytes / 1e6:.1f} MB ({fit} cycles) holds; a window "
                "keeps whole drives: raise stream_mb"
            )
        if b - lo > fit:
            windows.append(positions[lo:a])
            lo = a
    windows.append(positions[lo:])
    return windows


def open_stream(
    buffer: str | Buffer,
    split: str,
    max_bytes: int,
    positions: np.ndarray | None = None,
    subset: int | None = None,
    subset_rule: str = "stride",
    progress: bool = False,
    situations: Sequence[int] | None = None,
    read_ahead: bool = False,
    where: str = "TrainConfig.stream_mb",
) -> CycleStream:
    """The split (or ``positions``, named ``split``, as :func:`dse.irl.data.load_cycles` takes
    them) of ``buffer`` as a :class:`CycleStream` of windows of at most ``max_bytes`` (half of
    it with ``read_ahead``: the window in use and the one being read stay under the cap). Reads
    only the buffer's index (the windows load when used). Raises ValueError for an empty
    selection, a window cap below one drive (the message begins ``where``, the option that set
    the cap) or not positive."""
    buf = buffer if isinstance(buffer, Buffer) else Buffer(buffer)
    if not (isinstance(max_bytes, int) and max_bytes > 0):
        raise ValueError(f"open_stream(): max_bytes must be a positive integer, got {max_bytes!r}")
    positions = _split_positions(buf, split, situations, positions)
    positions, _ = _order(buf, positions)
    per_cycle = cycle_bytes(buf.policies, subset)
    window_bytes = max_bytes // 2 if read_ahead else max_bytes
    windows = _drive_windows(
        buf, positions, per_cycle, max(0, window_bytes - _fixed_bytes(subset)), split, where
    )
    kw: dict[str, Any] = {"subset": subset, "subset_rule": subset_rule, "progress": progress}
    return CycleStream(buf, split, windows, window_bytes, kw, buf.policies, read_ahead)

"""Pictures and animations of closed-loop drives among recorded traffic: every method's driven
path and ego box beside the human's over the map, with the scenario's other road users as
oriented boxes (a PNG of the whole drive, a GIF frame by frame).

Poses: a :class:`~dse.data.trajectory.Drive` holds the ego's REAR AXLE (its box centre lies
``wheelbase_m / 2`` ahead along yaw); a road user's recorded rows ``[t, x, y, yaw, v]`` hold
its box CENTRE. Drives and road users share the scenario's time.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import matplotlib

matplotlib.use("Agg")
import numpy as np
from matplotlib import colormaps
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import LineCollection, PolyCollection
from matplotlib.colors import same_color
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch, Polygon
from PIL import Image

from dse import _core
from dse.data.scenario import ScenarioDoc, validate_scenario
from dse.data.trajectory import Drive
from dse.irl.registry import HUMAN
from dse.util.io import atomic_path
from dse.viz.course import _box_corners, _draw_lanes, _draw_objects_and_stop_lines
from dse.viz.style import METHOD_COLORS

__all__ = [
    "VIEW_MARGIN_M",
    "animate_traffic_drive",
    "plot_traffic_drive",
    "road_user_boxes_at",
]

#: Margin (m) the view leaves around the union of the drives' paths.
VIEW_MARGIN_M = 15.0
# Recorded and planned time stamps are sums of 0.1 s steps that round differently: a time this
# close to a recording's first or last sample counts as inside it.
_TIME_TOL_S = 1e-6
_HUMAN_COLOR = "black"
_OTHERS_COLOR = "0.5"
_DRIVE_FIELDS = ("t", "x", "y", "yaw", "v", "a", "steer")


class _Vehicle(Protocol):
    """The ego's size and wheelbase in m (e.g. ``dse._core.VehicleParams``)."""

    length_m: float
    width_m: float
    wheelbase_m: float


# --------------------------------------------------------------------------------------------
# Recordings as tracks of box centres
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Track:
    """A box moving over time: times ``t`` (n,) s strictly increasing, centre ``x``, ``y`` (n,)
    m, unwrapped ``yaw`` (n,) rad (so that interpolation turns the short way), size in m."""

    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    yaw: np.ndarray
    length_m: float
    width_m: float

    def present(self, time_s: float) -> bool:
        """Whether ``time_s`` lies within the recording (first to last sample)."""
        return bool(self.t[0] - _TIME_TOL_S <= time_s <= self.t[-1] + _TIME_TOL_S)

    def centre_at(self, time_s: float | np.ndarray) -> np.ndarray:
        """(..., 2) centre in m at ``time_s``, linearly interpolated (held outside)."""
        return np.stack(
            [np.interp(time_s, self.t, self.x), np.interp(time_s, self.t, self.y)], axis=-1
        )

    def box_at(self, time_s: float) -> np.ndarray:
        """(4, 2) corners in m at ``time_s`` (see :func:`dse.viz.course._box_corners`)."""
        cx, cy = self.centre_at(time_s)
        yaw = np.interp(time_s, self.t, self.yaw)
        return _box_corners(cx, cy, yaw, self.length_m, self.width_m)


def _road_user_tracks(scenario: ScenarioDoc) -> list[_Track]:
    """The scenario's road users (rows ``[t, x, y, yaw, v]``, box centres) as tracks."""
    tracks = []
    for user in scenario.get("road_users", []):
        rows = np.asarray(user["trajectory"], dtype=float).reshape(-1, 5)
        tracks.append(
            _Track(
                t=rows[:, 0],
                x=rows[:, 1],
                y=rows[:, 2],
                yaw=np.unwrap(rows[:, 3]),
                length_m=float(user["length_m"]),
                width_m=float(user["width_m"]),
            )
        )
    return tracks


def _boxes_at(tracks: list[_Track], time_s: float) -> np.ndarray:
    """(M, 4, 2) corners in m of the tracks present at ``time_s``, in the tracks' order."""
    boxes = [tr.box_at(time_s) for tr in tracks if tr.present(time_s)]
    return np.asarray(boxes, dtype=float).reshape(-1, 4, 2)


def road_user_boxes_at(scenario: ScenarioDoc, time_s: float) -> np.ndarray:
    """(M, 4, 2) corners in m of the scenario's road users present at ``time_s`` (between their
    first and last recorded sample), in the scenario's order. Each box is ``length_m`` x
    ``width_m`` around the recorded centre, rotated by the recorded yaw (centre and yaw linearly
    interpolated, yaw the short way round); its corners run counter-clockwise from the front
    right: front right, front left, rear left, rear right."""
    validate_scenario(scenario, where="road_user_boxes_at()")
    return _boxes_at(_road_user_tracks(scenario), float(time_s))


def _check_drive(drive: Drive, name: str, where: str) -> None:
    """ValueError unless ``drive`` holds n >= 1 samples in every array, finite poses and
    strictly increasing times."""
    arrays = {f: np.asarray(getattr(drive, f), dtype=float) for f in _DRIVE_FIELDS}
    for f, a in arrays.items():
        if a.ndim != 1:
            raise ValueError(f"{where}: drive {name!r}: {f} must be 1-D, got shape {a.shape}")
    n = len(arrays["t"])
    if n == 0:
        raise ValueError(f"{where}: drive {name!r} is empty (t has no samples)")
    for f, a in arrays.items():
        if len(a) != n:
            raise ValueError(
                f"{where}: drive {name!r}: every array must have as many samples as t ({n}), "
                f"got {f} with {len(a)}"
            )
    for f in ("t", "x", "y", "yaw"):
        bad = ~np.isfinite(arrays[f])
        if bad.any():
            k = int(np.argmax(bad))
            raise ValueError(
                f"{where}: drive {name!r}: {f} must be finite, got {f}[{k}] = {arrays[f][k]}"
            )
    steps = np.diff(arrays["t"])
    if (steps <= 0.0).any():
        k = int(np.argmax(steps <= 0.0)) + 1
        raise ValueError(
            f"{where}: drive {name!r}: t must increase strictly, got t[{k}] = "
            f"{arrays['t'][k]} after {arrays['t'][k - 1]}"
        )


def _ego_track(drive: Drive, vehicle: _Vehicle) -> _Track:
    """The ego's box centres: the drive's rear axle moved ``wheelbase_m / 2`` along yaw."""
    yaw = np.asarray(drive.yaw, dtype=float)
    half_wb = 0.5 * vehicle.wheelbase_m
    return _Track(
        t=np.asarray(drive.t, dtype=float),
        x=np.asarray(drive.x, dtype=float) + half_wb * np.cos(yaw),
        y=np.asarray(drive.y, dtype=float) + half_wb * np.sin(yaw),
        yaw=np.unwrap(yaw),
        length_m=vehicle.length_m,
        width_m=vehicle.width_m,
    )


def _check_vehicle(vehicle: _Vehicle | None, where: str) -> _Vehicle:
    """``vehicle``, default the planner's (``PlannerParams().vehicle``); ValueError unless
    length_m, width_m and wheelbase_m are positive numbers."""
    veh: _Vehicle = vehicle if vehicle is not None else _core.PlannerParams().vehicle
    for key in ("length_m", "width_m", "wheelbase_m"):
        value = getattr(veh, key, None)
        if not (isinstance(value, int | float) and np.isfinite(value) and value > 0.0):
            raise ValueError(f"{where}: vehicle.{key} must be a positive number, got {value!r}")
    return veh


# --------------------------------------------------------------------------------------------
# The scene both pictures draw
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Method:
    """One method's drive, its ego track and its colour."""

    drive: Drive
    track: _Track
    color: Any


@dataclass(frozen=True)
class _Scene:
    """What both pictures draw: the human's drive and ego track, the methods' (``HUMAN`` left
    out), the road users' tracks, the view's corners ``lo``, ``hi`` (2,) m and the drives' time
    window ``t0`` .. ``t1`` s."""

    scenario: ScenarioDoc
    human: Drive
    human_track: _Track
    methods: dict[str, _Method]
    others: list[_Track]
    lo: np.ndarray
    hi: np.ndarray
    t0: float
    t1: float


def _method_colors(names: list[str]) -> dict[str, Any]:
    """Each method's colour from METHOD_COLORS, else (and where that is the human's black or the
    road users' grey) the first tab10 colour no other method uses."""
    reserved = [_HUMAN_COLOR, _OTHERS_COLOR]
    colors: dict[str, Any] = {}
    for name in names:
        c = METHOD_COLORS.get(name)
        if c is not None and not any(same_color(c, r) for r in reserved):
            colors[name] = c
    palette = [colormaps["tab10"](i) for i in range(10)]
    for name in names:
        if name not in colors:
            used = list(colors.values()) + reserved
            free = [p for p in palette if not any(same_color(p, u) for u in used)]
            colors[name] = free[0] if free else palette[len(colors) % 10]
    return {name: colors[name] for name in names}


def _scene(
    scenario: ScenarioDoc,
    human: Drive,
    drives: Mapping[str, Drive],
    vehicle: _Vehicle | None,
    where: str,
) -> _Scene:
    """Checks the inputs (ValueError naming ``where`` and the problem) and builds the scene."""
    validate_scenario(scenario, where=where)
    veh = _check_vehicle(vehicle, where)
    _check_drive(human, HUMAN, where)
    named = {name: d for name, d in drives.items() if name != HUMAN}
    for name, d in named.items():
        _check_drive(d, name, where)
    colors = _method_colors(list(named))
    methods = {n: _Method(d, _ego_track(d, veh), colors[n]) for n, d in named.items()}
    every = [human, *named.values()]
    xs = np.concatenate([np.asarray(d.x, dtype=float) for d in every])
    ys = np.concatenate([np.asarray(d.y, dtype=float) for d in every])
    return _Scene(
        scenario=scenario,
        human=human,
        human_track=_ego_track(human, veh),
        methods=methods,
        others=_road_user_tracks(scenario),
        lo=np.array([xs.min(), ys.min()]) - VIEW_MARGIN_M,
        hi=np.array([xs.max(), ys.max()]) + VIEW_MARGIN_M,
        t0=min(float(d.t[0]) for d in every),
        t1=max(float(d.t[-1]) for d in every),
    )


def _map_axes(scene: _Scene, long_in: float, dpi: int, title: str) -> tuple[Figure, Any]:
    """A figure (Agg canvas, no display) with the map (lanes, curbs, parked cars, stop lines of
    :mod:`dse.viz.course`) in an equal-aspect view of the scene: its longer side ``long_in``
    inches along the view's longer side, the other at least 0.6 of it, its pixel size even
    (what GIF and video encoders prefer). Lay it out with :func:`_lay_out`."""
    span = scene.hi - scene.lo
    short_in = float(np.clip(long_in * span.min() / span.max(), 0.6 * long_in, long_in))
    w_in, h_in = (long_in, short_in) if span[0] >= span[1] else (short_in, long_in)
    w_px, h_px = (2 * round(0.5 * v * dpi) for v in (w_in, h_in))
    # Agg truncates inches * dpi to whole pixels (58 / 100 * 100 gives 57.99...): a hundredth of
    # a pixel more keeps the count.
    fig = Figure(figsize=((w_px + 0.01) / dpi, (h_px + 0.01) / dpi), dpi=dpi)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    _draw_lanes(ax, scene.scenario)
    _draw_objects_and_stop_lines(ax, scene.scenario)
    ax.set_aspect("equal")
    ax.set_xlim(scene.lo[0], scene.hi[0])
    ax.set_ylim(scene.lo[1], scene.hi[1])
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(title or str(scene.scenario.get("name", "scenario")), fontsize=9)
    return fig, ax


def _lay_out(fig: Figure, ax: Any, scene: _Scene) -> None:
    """Tight layout with the view filling the axes box (widened to its aspect before and after,
    as the layout moves the box by the tick labels the view gives)."""
    _fill_axes(ax, scene)
    fig.tight_layout()
    _fill_axes(ax, scene)
    # tight_layout leaves a placeholder layout engine, which makes every savefig draw twice.
    fig.set_layout_engine(None)


def _fill_axes(ax: Any, scene: _Scene) -> None:
    """Widens the view around the scene's centre to the axes box's aspect, so that the map fills
    the box instead of the box shrinking to the view."""
    box = ax.get_position(original=True)
    fig_w, fig_h = ax.get_figure().get_size_inches()
    ratio = (box.height * fig_h) / (box.width * fig_w)
    centre, span = 0.5 * (scene.lo + scene.hi), scene.hi - scene.lo
    span = np.maximum(span, [span[1] / ratio, span[0] * ratio])
    ax.set_xlim(centre[0] - 0.5 * span[0], centre[0] + 0.5 * span[0])
    ax.set_ylim(centre[1] - 0.5 * span[1], centre[1] + 0.5 * span[1])


def _legend_handles(scene: _Scene, others: Any) -> list[Any]:
    """Legend entries: the human, each method (its colour) and ``others``, the road users'."""
    handles: list[Any] = [Line2D([], [], color=_HUMAN_COLOR, lw=2.2, label=HUMAN)]
    handles += [Line2D([], [], color=m.color, lw=1.4, label=n) for n, m in scene.methods.items()]
    return [*handles, others]


# --------------------------------------------------------------------------------------------
# The picture
# --------------------------------------------------------------------------------------------


def _draw_others(ax: Any, scene: _Scene) -> None:
    """The road users' recorded paths within the time window (thin grey) and their boxes at its
    start (grey) and end (lighter)."""
    segments = []
    for tr in scene.others:
        keep = (tr.t >= scene.t0 - _TIME_TOL_S) & (tr.t <= scene.t1 + _TIME_TOL_S)
        if keep.sum() >= 2:
            segments.append(np.column_stack([tr.x[keep], tr.y[keep]]))
    ax.add_collection(LineCollection(segments, colors=_OTHERS_COLOR, linewidths=0.6, zorder=6))
    for time_s, face, edge in ((scene.t0, "0.6", "0.2"), (scene.t1, "0.88", "0.55")):
        boxes = _boxes_at(scene.others, time_s)
        ax.add_collection(PolyCollection(list(boxes), fc=face, ec=edge, lw=0.5, zorder=7))


def _mark_collisions(
    ax: Any, scene: _Scene, collisions: Mapping[str, list[float]], where: str
) -> list[Any]:
    """A red X at each method's ego centre at the times its collisions start; returns the legend
    entry (none without collisions). ValueError for an unknown method or a time off its drive."""
    points = []
    for name, times in collisions.items():
        if name not in scene.methods:
            raise ValueError(
                f"{where}: collisions names method {name!r}, which is not among the drives "
                f"{sorted(scene.methods)}"
            )
        track = scene.methods[name].track
        for time_s in times:
            if not track.present(float(time_s)):
                raise ValueError(
                    f"{where}: collision time of {name!r} must lie in its drive "
                    f"[{track.t[0]}, {track.t[-1]}] s, got {time_s}"
                )
            points.append(track.centre_at(float(time_s)))
    if not points:
        return []
    xy = np.asarray(points)
    ax.scatter(xy[:, 0], xy[:, 1], marker="x", s=70, linewidths=2.0, color="red", zorder=12)
    return [Line2D([], [], ls="", marker="x", ms=8, mew=2.0, color="red", label="collision start")]


def plot_traffic_drive(
    scenario: ScenarioDoc,
    human: Drive,
    drives: dict[str, Drive],
    path: Path,
    *,
    title: str = "",
    collisions: dict[str, list[float]] | None = None,
    vehicle: _Vehicle | None = None,
) -> Path:
    """Writes a PNG of closed-loop drives among recorded traffic to ``path``: the map (lanes,
    curbs, parked cars, stop lines), the human's driven path (black, thick; its ego box at its
    end as a black outline), each method's driven path in its colour with its ego box at its
    end, and the other road users' recorded paths over the drives' time window (thin grey) with
    their boxes at the window's start (grey) and end (lighter).

    ``drives``: method -> drive (a ``HUMAN`` entry is left out: the human is ``human``). Paths
    are the rear axle as recorded; ego boxes are ``vehicle``'s length_m x width_m (default
    ``PlannerParams().vehicle``) around rear axle + wheelbase_m / 2 along yaw. ``collisions``:
    method -> scenario times (s) at which a collision starts, each marked with a red X at the
    ego's centre. The view is the union of the drives' paths plus VIEW_MARGIN_M. Raises
    ValueError for an invalid scenario, an empty drive or one whose arrays differ in length, or
    a collision of an unknown method or off its drive. Returns ``path``."""
    where = "plot_traffic_drive()"
    scene = _scene(scenario, human, drives, vehicle, where)
    fig, ax = _map_axes(scene, long_in=12.0, dpi=150, title=title)
    _draw_others(ax, scene)
    ax.plot(human.x, human.y, color=_HUMAN_COLOR, lw=2.2, zorder=9)
    end = scene.human_track.box_at(float(human.t[-1]))
    # The human's outline over the methods' filled boxes.
    ax.add_patch(Polygon(end, closed=True, fill=False, ec=_HUMAN_COLOR, lw=1.2, zorder=11.5))
    for m in scene.methods.values():
        ax.plot(m.drive.x, m.drive.y, color=m.color, lw=1.3, zorder=10)
        box = m.track.box_at(float(m.track.t[-1]))
        ax.add_patch(
            Polygon(box, closed=True, fc=m.color, ec=m.color, lw=1.0, alpha=0.45, zorder=11)
        )
    others = Line2D([], [], color=_OTHERS_COLOR, lw=0.7, label="other road users (recorded)")
    handles = _legend_handles(scene, others) + _mark_collisions(ax, scene, collisions or {}, where)
    ax.legend(handles=handles, loc="best", fontsize=8, framealpha=0.9)
    ax.text(
        0.01,
        0.01,
        f"road users at t = {scene.t0:.1f} s (grey) and {scene.t1:.1f} s (light)",
        transform=ax.transAxes,
        fontsize=7,
        color="0.3",
    )
    _lay_out(fig, ax, scene)
    out = Path(path)
    fig.savefig(out)
    return out


# --------------------------------------------------------------------------------------------
# The animation
# --------------------------------------------------------------------------------------------


def _frame_times(t: np.ndarray, max_frames: int) -> np.ndarray:
    """At most ``max_frames`` of the time stamps ``t`` (n,), evenly spread, first and last kept
    (indices round(linspace(0, n - 1, k)), distinct since their step is >= 1)."""
    k = min(len(t), max_frames)
    return np.asarray(t, dtype=float)[np.round(np.linspace(0, len(t) - 1, k)).astype(int)]


@dataclass
class _Frame:
    """The artists a frame moves: the road users' boxes, and per ego (the human first) its path
    so far, its box, its drive and its track."""

    others: PolyCollection
    egos: list[tuple[Line2D, Polygon, Drive, _Track]]
    clock: Any

    def artists(self) -> list[Any]:
        """Every artist a frame moves."""
        return [self.others, self.clock, *(a for line, box, _, _ in self.egos for a in (line, box))]

    def update(self, scene: _Scene, time_s: float) -> None:
        """Moves every artist to ``time_s`` (an ego's box is hidden outside its drive)."""
        self.others.set_verts(list(_boxes_at(scene.others, time_s)))
        for line, box, drive, track in self.egos:
            k = int(np.searchsorted(track.t, time_s + _TIME_TOL_S, side="right"))
            line.set_data(drive.x[:k], drive.y[:k])
            box.set_visible(track.present(time_s))
            if box.get_visible():
                box.set_xy(track.box_at(time_s))
        self.clock.set_text(f"t = {time_s:.2f} s")


def _frame_artists(ax: Any, scene: _Scene) -> _Frame:
    """Creates the artists the frames update (empty until the first update)."""
    others = PolyCollection([], fc="0.7", ec="0.3", lw=0.5, zorder=7)
    ax.add_collection(others)
    egos = []
    styles = [(scene.human, scene.human_track, _HUMAN_COLOR, 2.0, False)]
    styles += [(m.drive, m.track, m.color, 1.3, True) for m in scene.methods.values()]
    for z, (drive, track, color, lw, filled) in enumerate(styles):
        (line,) = ax.plot([], [], color=color, lw=lw, zorder=9 + z)
        # The human's outline (z = 0) over the methods' filled boxes.
        box = Polygon(
            np.zeros((4, 2)), closed=True, ec=color, lw=1.2, zorder=29 if z == 0 else 20 + z
        )
        box.set_fill(filled)
        if filled:
            box.set_facecolor(color)
            box.set_alpha(0.5)
        ax.add_patch(box)
        egos.append((line, box, drive, track))
    clock = ax.text(
        0.01,
        0.98,
        "",
        transform=ax.transAxes,
        va="top",
        fontsize=9,
        bbox={"fc": "white", "ec": "0.6", "alpha": 0.9},
        zorder=31,
    )
    return _Frame(others=others, egos=egos, clock=clock)


def _blitted_frames(
    fig: Figure, ax: Any, scene: _Scene, frame: _Frame, times: np.ndarray
) -> list[Image.Image]:
    """The frames at ``times``, each in 256 colours (Pillow's fast octree: the pictures hold few
    colours). The map, the axes and the legend do not move: they are drawn once, and each frame
    restores that background and draws only the moving artists over it, in their z-order (all of
    them lie above the map), about 4x faster than redrawing the whole figure per frame."""
    moving = sorted(frame.artists(), key=lambda a: a.get_zorder())
    for artist in moving:
        artist.set_animated(True)  # left out of the background
    canvas = fig.canvas
    assert isinstance(canvas, FigureCanvasAgg)  # _map_axes's: blitting needs Agg's buffers
    canvas.draw()
    background = canvas.copy_from_bbox(fig.bbox)
    frames = []
    for time_s in times:
        frame.update(scene, float(time_s))
        canvas.restore_region(background)
        for artist in moving:
            ax.draw_artist(artist)
        rgb = Image.fromarray(np.asarray(canvas.buffer_rgba())[..., :3])
        frames.append(rgb.quantize(method=Image.Quantize.FASTOCTREE))
    return frames


def animate_traffic_drive(
    scenario: ScenarioDoc,
    human: Drive,
    drives: dict[str, Drive],
    path: Path,
    *,
    fps: int = 10,
    max_frames: int = 200,
    title: str = "",
    vehicle: _Vehicle | None = None,
) -> Path:
    """Writes a GIF of closed-loop drives among recorded traffic to ``path`` (matplotlib's
    PillowWriter, ``fps`` frames a second), one frame per time stamp of ``human`` (evenly
    subsampled to at most ``max_frames``, first and last kept): the map, the other road users'
    boxes at that time (interpolated; none before their first or after their last sample), the
    human's ego box (black outline) and each method's (filled, its colour; hidden outside its
    drive) with their paths so far, and the time. Drives, ego boxes and the fixed view are as in
    :func:`plot_traffic_drive`. Raises ValueError as it does, and for ``fps`` or ``max_frames``
    < 1. Returns ``path``."""
    where = "animate_traffic_drive()"
    for key, value in (("fps", fps), ("max_frames", max_frames)):
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ValueError(f"{where}: {key} must be an integer >= 1, got {value!r}")
    scene = _scene(scenario, human, drives, vehicle, where)
    fig, ax = _map_axes(scene, long_in=8.0, dpi=100, title=title)
    frame = _frame_artists(ax, scene)
    ax.legend(
        handles=_legend_handles(scene, Patch(fc="0.7", ec="0.3", lw=0.5, label="other road users")),
        loc="upper center",
        bbox_to_anchor=(0.5, -0.1),
        # As many columns as about 1.7 inches each fit across.
        ncol=max(1, min(len(scene.methods) + 2, int(fig.get_figwidth() / 1.7))),
        fontsize=8,
    )
    _lay_out(fig, ax, scene)
    out = Path(path)
    times = _frame_times(np.asarray(human.t, dtype=float), max_frames)
    first, *rest = _blitted_frames(fig, ax, scene, frame, times)
    with atomic_path(out, suffix=".gif") as tmp:
        first.save(tmp, save_all=True, append_images=rest, duration=int(1000 / fps), loop=0)
    return out

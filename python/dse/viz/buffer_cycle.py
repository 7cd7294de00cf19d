"""Pictures of buffered cycles: the policy set over the feature map, coloured by value, with the
human demonstration and its projection (the paper's Fig. 1, top view)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from dse import _core
from dse.data.buffer import Buffer
from dse.sim.playback import PlaybackConfig
from dse.util.io import read_json
from dse.viz.policy_set import plot_policy_set

__all__ = [
    "plot_buffer_cycle",
    "road_users_at",
]


def road_users_at(scenario_path: str | Path, time_s: float) -> np.ndarray:
    """(U, 2) positions of the scenario's recorded road users at ``time_s`` (those whose
    recording covers it), linearly interpolated."""
    sc = read_json(scenario_path)
    out = []
    for user in sc.get("road_users", []):
        rows = np.asarray(user.get("trajectory", []), dtype=float)
        if rows.ndim == 2 and len(rows) >= 2 and rows[0, 0] <= time_s <= rows[-1, 0]:
            out.append(
                [
                    np.interp(time_s, rows[:, 0], rows[:, 1]),
                    np.interp(time_s, rows[:, 0], rows[:, 2]),
                ]
            )
    return np.asarray(out, dtype=float).reshape(-1, 2)


def plot_buffer_cycle(
    buffer: str | Path | Buffer,
    position: int,
    out: str | Path,
    *,
    theta: np.ndarray | None = None,
    label: str = "",
) -> Path:
    """Re-plans buffered cycle ``position`` (the planner is deterministic: same state, time, seed
    and parameters give the same set) in the scenario it was recorded in and draws it with the
    human path, the demonstration and the other road users at that time.

    ``theta``: (15,) raw weights the set is coloured by (and whose optimal policy is drawn);
    default the buffer's theta0. ``label``: added to the title (e.g. the method)."""
    buf = buffer if isinstance(buffer, Buffer) else Buffer(buffer)
    if not 0 <= position < len(buf):
        raise ValueError(f"cycle position must be in [0, {len(buf)}), got {position}")
    m = buf.manifest
    fields = ["ego_state", "time_s", "demo_index", "demo_distance", "situation", "human_path"]
    cyc = buf.read(np.asarray([position]), fields)
    playback = PlaybackConfig.from_manifest(m)
    scenario_path = buf.scenario_path(position)
    scenario = _core.Scenario.load(scenario_path)
    planner = _core.Planner(scenario, playback.planner_params())
    weights = np.asarray(theta if theta is not None else m.get("theta0", _core.default_theta()))
    time_s = float(cyc["time_s"][0])
    ps = planner.plan(cyc["ego_state"][0], weights.astype(np.float64), time_s)
    human = cyc["human_path"][0]
    human = human[np.isfinite(human[:, 0])]
    rows = np.column_stack([np.zeros(len(human)), human])
    source = buf.shard_attrs(position).get("source")
    title = (
        (f"{label}: " if label else "")
        + (f"{source}\n" if source else "")
        + f"cycle {position}: situation {int(cyc['situation'][0])}, t = {time_s:.1f} s, "
        f"d(ζ, π^D) = {cyc['demo_distance'][0]:.2f} m"
    )
    path = plot_policy_set(
        planner,
        ps,
        out,
        human=rows,
        demo_index=int(cyc["demo_index"][0]),
        title=title,
        others=road_users_at(scenario_path, time_s),
    )
    meta = Path(out).with_suffix(".json")
    payload = {
        "buffer": str(buf.root),
        "position": position,
        "scenario": scenario_path,
        "theta": [float(x) for x in weights],
        "optimal_index": int(ps.optimal_index),
    }
    meta.write_text(json.dumps(payload, indent=2) + "\n")
    return path

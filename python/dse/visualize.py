"""Pictures of buffered cycles: the policy set over the feature map, coloured by value, with the
human demonstration and its projection (the paper's Fig. 1, top view)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from dse import _core
from dse.buffer import Buffer
from dse.plotting import plot_policy_set


def plot_buffer_cycle(buffer: str | Path | Buffer, position: int, out: str | Path) -> Path:
    """Re-plans buffered cycle ``position`` (the planner is deterministic: same state, time, seed
    and parameters give the same set) and draws it with the human path and the demonstration."""
    buf = buffer if isinstance(buffer, Buffer) else Buffer(buffer)
    if not 0 <= position < len(buf):
        raise ValueError(f"cycle position must be in [0, {len(buf)}), got {position}")
    m = buf.manifest
    fields = ["ego_state", "time_s", "demo_index", "demo_distance", "situation", "human_path"]
    cyc = buf.read(np.asarray([position]), fields)
    playback = m["playback"]
    scenario = _core.Scenario.load(m["scenario"])
    params = _core.PlannerParams()
    params.tree.branching = _core.PolicyTreeParams.branching_for(int(m["policies"]))
    params.tree.horizon_s = playback["horizon_s"]
    params.tree.dt_s = playback["dt_s"]
    params.tree.seed = playback["seed"]
    planner = _core.Planner(scenario, params)
    theta0 = np.asarray(m.get("theta0", _core.default_theta()))
    ps = planner.plan(cyc["ego_state"][0], theta0, float(cyc["time_s"][0]))
    human = cyc["human_path"][0]
    human = human[np.isfinite(human[:, 0])]
    rows = np.column_stack([np.zeros(len(human)), human])
    title = (
        f"cycle {position}: situation {int(cyc['situation'][0])}, t = {cyc['time_s'][0]:.1f} s, "
        f"d(ζ, π^D) = {cyc['demo_distance'][0]:.2f} m"
    )
    path = plot_policy_set(
        planner, ps, out, human=rows, demo_index=int(cyc["demo_index"][0]), title=title
    )
    meta = Path(out).with_suffix(".json")
    meta.write_text(json.dumps({"buffer": str(buf.root), "position": position}, indent=2) + "\n")
    return path

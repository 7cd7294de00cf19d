"""Interactive figures for the HTML report (plotly): what a person would rather explore than
read off a picture. Each function returns an HTML fragment (a ``div`` and its script) that needs
plotly.js once on the page; :func:`dse.report.html.write_html_page` adds it."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import plotly.graph_objects as go
import plotly.io as pio

__all__ = [
    "theta_along_drive",
]


def theta_along_drive(
    evals: dict[str, dict[str, Any]],
    methods: Sequence[str],
    where: tuple[str, int],
    names: Sequence[str],
    title: str,
) -> str:
    """log10 θ per cycle of each method along the evaluated cycles whose array ``where[0]``
    (``segment_id``, ``drive_id``) equals ``where[1]`` (the static figure's data, see
    :func:`dse.viz.evaluation.plot_weights_per_cycle`): one line per feature, a menu to choose
    the method, the value of every feature on hover; an empty string when no method has a cycle
    there."""
    key, value = where
    fig = go.Figure()
    shown: list[str] = []
    for m in methods:
        c = evals[m]["arrays"]
        sel = np.flatnonzero(c[key] == value)
        if len(sel) == 0:
            continue
        t = c["time_s"][sel] - c["time_s"][sel][0]
        log_theta = np.log10(np.maximum(c["theta_raw"][sel], 1e-12))
        for k, name in enumerate(names):
            fig.add_trace(
                go.Scatter(
                    x=np.round(t, 2),
                    y=np.round(log_theta[:, k], 4),
                    mode="lines",
                    name=name,
                    legendgroup=name,
                    visible=not shown,
                    hovertemplate=f"{m}<br>{name}: %{{y:.3f}}<br>t = %{{x:.1f}} s<extra></extra>",
                )
            )
        shown.append(m)
    if not shown:
        return ""
    n = len(names)
    buttons = [
        {
            "label": m,
            "method": "update",
            "args": [{"visible": [j // n == i for j in range(n * len(shown))]}],
        }
        for i, m in enumerate(shown)
    ]
    fig.update_layout(
        title=title,
        xaxis_title="time in segment (s)",
        yaxis_title="log10 θ (raw features)",
        updatemenus=[{"buttons": buttons, "x": 1.0, "y": 1.22, "xanchor": "right"}],
        height=480,
        margin={"l": 60, "r": 20, "t": 70, "b": 50},
        template="plotly_white",
    )
    html: str = pio.to_html(fig, full_html=False, include_plotlyjs=False)
    return html

"""Colours every picture uses for the same thing: one per method (and for the hand-tuned
baseline and the human), one per situation."""

from __future__ import annotations

from dse.irl.registry import BASELINE, DIRECT_SEARCH, HUMAN

__all__ = [
    "METHOD_COLORS",
    "SITUATION_COLORS",
]

#: Matplotlib colours of the methods, the baseline theta0 and the human.
METHOD_COLORS = {
    HUMAN: "magenta",
    BASELINE: "0.5",
    "piirl": "tab:blue",
    "piirl-situation": "tab:cyan",
    "pilirl": "tab:green",
    "pidirl": "tab:red",
    "pidirl-set": "tab:orange",
    DIRECT_SEARCH: "black",
}
#: Situation id -> colour of its route segments.
SITUATION_COLORS = {1: "#d62728", 2: "#ff7f0e", 3: "#1f77b4", 4: "#2ca02c"}

"""Layer 2, importers of recorded driving from other formats (CommonRoad)."""

from dse.importers import commonroad

__all__ = ["commonroad"]

"""CommonRoad import (``dse import commonroad``): CommonRoad files (e.g. the NGSIM recordings) as
dse scenarios and human odometry, one scenario and one drive per recorded vehicle.

Split along the import's seams, each a module: :mod:`.reader` (commonroad-io, options, skips),
:mod:`.map` (lanelets to lanes, curbs, stop lines and lights), :mod:`.tracks` (recorded
obstacles), :mod:`.route` (route matching), :mod:`.situations` (labels and segments),
:mod:`.drives` (a track's odometry and road users), :mod:`.convert` (one file) and
:mod:`.batch` (a batch of files on an executor, its resume and summary).
"""

from dse.importers.commonroad.batch import ImportSummary, import_commonroad
from dse.importers.commonroad.convert import (
    FileResult,
    collect_files,
    file_split,
    import_file,
)
from dse.importers.commonroad.map import MapData, convert_map, light_schedule
from dse.importers.commonroad.reader import (
    CommonRoadImportError,
    ImportConfig,
    Skip,
    read_commonroad,
)
from dse.importers.commonroad.route import match_route
from dse.importers.commonroad.situations import (
    hindsight_situations,
    situation_segments,
)
from dse.importers.commonroad.tracks import TrackData, check_track, read_tracks

__all__ = [
    "CommonRoadImportError",
    "FileResult",
    "ImportConfig",
    "ImportSummary",
    "MapData",
    "Skip",
    "TrackData",
    "check_track",
    "collect_files",
    "convert_map",
    "file_split",
    "hindsight_situations",
    "import_commonroad",
    "import_file",
    "light_schedule",
    "match_route",
    "read_commonroad",
    "read_tracks",
    "situation_segments",
]

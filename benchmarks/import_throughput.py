"""CommonRoad import and buffer-build throughput on the real NGSIM files: scenarios (files) per
second and tracks per second of ``dse.importers.commonroad.import_commonroad``, then cycles per
second of ``dse.sim.multi_playback.build_multi_buffer`` (one buffer over the longest imported
drives, each in its own scenario) at a small policy count.

Usage: python benchmarks/import_throughput.py [--data ../shared/data/ngsim-commonroad]
           [--folders lankershim-2 peachtree us101 with-traffic-lights] [--files-per-folder 3]
           [--drives 4] [--policies 256] [--stride 5] [--workers 1] [--out DIR]
Not a test: one timed pass (the files are read from disk once; the OS cache is warm after the
first run). Prints one JSON object.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

from dse.importers.commonroad import ImportConfig, import_commonroad
from dse.sim.multi_playback import SelectionConfig, build_multi_buffer, find_drive_sources
from dse.sim.playback import PlaybackConfig

HERE = Path(__file__).resolve().parent
DEFAULT_DATA = HERE.parents[1] / "shared" / "data" / "ngsim-commonroad"
FOLDERS = ["lankershim-1", "lankershim-2", "peachtree", "us101", "with-traffic-lights"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=DEFAULT_DATA)
    parser.add_argument("--folders", nargs="+", default=FOLDERS)
    parser.add_argument(
        "--files-per-folder", type=int, default=0, help="first k files of each folder (0: all)"
    )
    parser.add_argument("--drives", type=int, default=4, help="drives played back")
    parser.add_argument("--policies", type=int, default=256)
    parser.add_argument("--horizon-s", type=float, default=5.0)
    parser.add_argument("--stride", type=int, default=5, help="plan every k-th sample")
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--out", type=Path, default=None, help="keep the outputs here")
    args = parser.parse_args()
    if not args.data.is_dir():
        raise SystemExit(
            f"{args.data} is absent: the NGSIM CommonRoad files live in ../shared/data"
        )

    files: list[Path] = []
    for folder in args.folders:
        found = sorted((args.data / folder).glob("*.xml"))
        files.extend(found[: args.files_per_folder] if args.files_per_folder else found)
    with tempfile.TemporaryDirectory() as tmp:
        out = args.out or Path(tmp)
        t0 = time.perf_counter()
        summary = import_commonroad(
            files, out / "import", ImportConfig(), report=lambda s: None, workers=args.workers
        )
        import_s = time.perf_counter() - t0
        d = summary.to_dict()
        per_folder: dict[str, dict[str, float]] = {}
        for r in summary.results:
            f = per_folder.setdefault(r.folder, {"files": 0, "tracks": 0, "seconds": 0.0})
            f["files"] += 1
            f["tracks"] += len(r.tracks)
            f["seconds"] += r.seconds
        for f in per_folder.values():
            f["files_per_s"] = round(f["files"] / f["seconds"], 3) if f["seconds"] else 0.0
            f["seconds"] = round(f["seconds"], 3)

        # Playback: the longest drives first, all of them into ONE multi-scenario buffer.
        tracks = sorted(
            (t for r in summary.results for t in r.tracks), key=lambda t: -t["samples"]
        )[: args.drives]
        config = PlaybackConfig(
            policies=args.policies,
            horizon_s=args.horizon_s,
            min_future_s=args.horizon_s,
            cycle_stride=args.stride,
        )
        sources = find_drive_sources([t["scenario"] for t in tracks])
        res = build_multi_buffer(
            sources,
            out / "buffer",
            config,
            SelectionConfig(min_track_s=args.horizon_s),
            workers=args.workers,
            progress=False,
        )
        cycles, filtered, seconds = res["cycles"], res["filtered"], res["seconds"]
    print(
        json.dumps(
            {
                "files": len(files),
                "imported_files": d["imported_files"],
                "tracks": d["tracks"],
                "import_workers": args.workers,
                "import_s": round(import_s, 3),
                "scenarios_per_s": round(len(files) / import_s, 3),
                "tracks_per_s": round(d["tracks"] / import_s, 3),
                "per_folder": per_folder,
                "skipped_counts": d["skipped_counts"],
                "buffer": {
                    "drives": len(tracks),
                    "policies": args.policies,
                    "horizon_s": args.horizon_s,
                    "stride": args.stride,
                    "workers": args.workers,
                    "cycles": cycles,
                    "filtered": filtered,
                    "seconds": round(seconds, 3),
                    "cycles_per_s": round(cycles / seconds, 2) if seconds else 0.0,
                },
            },
            indent=2,
        )
    )


if __name__ == "__main__":
    main()

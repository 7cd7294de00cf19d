"""The expert study: expert drives under the hidden theta*(situation), one buffer per
demonstration mode, every inverse-RL method trained on each, evaluated against theta* (match
rate, argmax agreement, EVD) and reported.

Usage: python benchmarks/expert_study.py [--out runs/expert-study] [--drives 2] [--policies 1024]
    [--epochs 20] [--modes boltzmann,optimal,projected] [--methods piirl,...]

Writes OUT/drive{k}.csv (the expert's odometry, ``dse drive --expert``), OUT/buffer-MODE
(``dse buffer build --expert-demonstrations MODE``), OUT/MODE/<method>/ (``dse train``, then
``dse evaluate --expert``), OUT/MODE/report.md (``dse report --expert``) and OUT/study.json, and
prints the figures as a Markdown table. Finished steps are skipped on a rerun. Not a test.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

from dse.data.odometry import Odometry
from dse.data.scenario import write_scenario
from dse.eval.open_loop import EvaluateConfig, evaluate_baseline, evaluate_run
from dse.irl.registry import METHODS
from dse.irl.train import TrainConfig, train
from dse.report.synthetic import ReportConfig, write_report
from dse.sim.course import default_course
from dse.sim.expert import drive_expert
from dse.sim.playback import PlaybackConfig, build_buffer


def expert_block(summary: dict[str, Any]) -> dict[str, float]:
    x = summary["expert"]
    return {
        "match_rate": x["match_rate"],
        "argmax_agreement": x["argmax_agreement"],
        "evd_mean": x["evd"]["mean"],
        "evd_median": x["evd"]["median"],
        "test_ed": summary["ed"]["mean"],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("runs/expert-study"))
    parser.add_argument("--drives", type=int, default=2)
    parser.add_argument("--policies", type=int, default=1024)
    parser.add_argument("--epochs", type=int, default=20)
    parser.add_argument("--modes", default="boltzmann,optimal,projected")
    parser.add_argument("--methods", default=",".join(METHODS))
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    scenario = default_course()
    course = out / "course.json"
    write_scenario(scenario, course)
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    drives = []
    for k in range(args.drives):
        csv = out / f"drive{k}.csv"
        if not csv.exists():
            drive_expert(scenario, str(course), seed=k, policies=args.policies).to_csv(csv)
        drives.append(Odometry.from_csv(csv))
    timings["drives_s"] = time.perf_counter() - t0
    study: dict[str, Any] = {"args": {k: str(v) for k, v in vars(args).items()}, "modes": {}}
    for mode in args.modes.split(","):
        t0 = time.perf_counter()
        buffer = out / f"buffer-{mode}"
        config = PlaybackConfig(policies=args.policies, demonstrations=mode)
        build_buffer(course, scenario, drives, buffer, config, workers=args.workers)
        timings[f"buffer_{mode}_s"] = time.perf_counter() - t0
        runs = out / mode
        ev_cfg = EvaluateConfig(expert=True, threads=args.threads)
        rows = {"baseline": expert_block(evaluate_baseline(buffer, ev_cfg)["summary"])}
        for method in args.methods.split(","):
            t0 = time.perf_counter()
            run = runs / method
            if not (run / "model.pt").exists():
                tc = TrainConfig(method=method, epochs=args.epochs, threads=args.threads)
                train(buffer, tc, run, resume=(run / "checkpoints").exists())
            summary = evaluate_run(run, ev_cfg)
            rows[method] = expert_block(summary)
            timings[f"{mode}_{method}_s"] = time.perf_counter() - t0
        write_report(runs, ReportConfig(expert=True))
        study["modes"][mode] = rows
        print(f"\n### demonstrations = {mode} ({runs / 'report.md'})\n")
        print("| method | match rate | argmax agreement | EVD mean | EVD median | test ED (m) |")
        print("|---|---|---|---|---|---|")
        for name, r in rows.items():
            print(
                f"| {name} | {100 * r['match_rate']:.1f} % | {100 * r['argmax_agreement']:.1f} % "
                f"| {r['evd_mean']:.3g} | {r['evd_median']:.3g} | {r['test_ed']:.3f} |"
            )
    study["timings_s"] = timings
    (out / "study.json").write_text(json.dumps(study, indent=2) + "\n")
    print(f"\nwrote {out / 'study.json'}")


if __name__ == "__main__":
    main()

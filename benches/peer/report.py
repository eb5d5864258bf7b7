#!/usr/bin/env python3
"""The peer benchmark's results (run.sh).

report.py collect CASE SIDE COUNT SHORT LONG: one JSON line per engine for a
configuration (CASE/<steps>/ holds each run's logs, wall.json and peak RSS).
report.py table RESULTS: the markdown table of RESULTS.jsonl.
"""
import json
import os
import re
import sys


def ours_run(run):
    metrics = json.load(open(os.path.join(run, "ours", "metrics.json")))
    steps = [json.loads(l) for l in open(os.path.join(run, "ours", "log.jsonl"))]
    return {
        "psnr": metrics["test_psnr"],
        "splats": steps[-1]["surfels"],
        # The median step as the engine times it itself (the host's clock).
        "step_ms_internal": sorted(s["step_ms"] for s in steps)[len(steps) // 2],
    }


def peer_run(run):
    text = open(os.path.join(run, "peer.log"), errors="replace").read()
    evals = re.findall(r"Eval iter (\d+): PSNR ([0-9.]+)", text)
    if not evals:
        sys.exit(f"{run}/peer.log: no evaluation (did it fail?)")
    return {"psnr": float(evals[-1][1])}


def collect(case, side, count, short, long):
    rows = {}
    for engine, read in (("ours", ours_run), ("peer", peer_run)):
        runs = {}
        for steps in (short, long):
            run = os.path.join(case, str(steps))
            wall = json.load(open(os.path.join(run, "wall.json")))
            seconds = wall["middle"] - wall["start"] if engine == "ours" else wall["end"] - wall["middle"]
            rss_mib = int(open(os.path.join(run, f"{engine}.rss")).read().split()[-1]) / 1024
            runs[steps] = dict(read(run), wall_s=seconds, peak_rss_mib=rss_mib)
        s, l = runs[short], runs[long]
        rows[engine] = {
            "engine": engine,
            "side": side,
            "splats": count,
            "step_s": (l["wall_s"] - s["wall_s"]) / (long - short),
            "runs": {str(k): v for k, v in runs.items()},
        }
    for row in rows.values():
        row["step_ratio_to_peer"] = row["step_s"] / rows["peer"]["step_s"]
        print(json.dumps(row))


def table(path):
    rows = [json.loads(l) for l in open(path)]
    print("| side | splats | engine | s / step | ratio to peer | PSNR, short run (wall s) | PSNR, long run (wall s) | peak RSS (MiB) |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    for r in rows:
        short, long = sorted(r["runs"].items(), key=lambda kv: int(kv[0]))
        cell = lambda run: f"{run[1]['psnr']:.2f} dB ({run[1]['wall_s']:.0f} s, {run[0]} steps)"
        rss = max(run["peak_rss_mib"] for run in r["runs"].values())
        print(
            f"| {r['side']} | {r['splats']} | {r['engine']} | {r['step_s']:.3f} | "
            f"{r['step_ratio_to_peer']:.2f} | {cell(short)} | {cell(long)} | {rss:.0f} |"
        )


if sys.argv[1] == "collect":
    collect(sys.argv[2], int(sys.argv[3]), int(sys.argv[4]), int(sys.argv[5]), int(sys.argv[6]))
else:
    table(sys.argv[2])

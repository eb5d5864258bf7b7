#!/usr/bin/env bash
# The static fit beside a peer on the same scene, device and machine:
# seconds per step at matched splat counts, held-out PSNR against training
# time, peak memory. One static timestamp of the built-in scene (nerfstudio
# layout, no lens distortion), both engines starting from the same points
# with growth and opacity resets off so the counts stay matched; each
# configuration runs ours then the peer, back to back.
#
#   PEER=/path/to/brush_cli benches/peer/run.sh [OUT]
#
# PEER is brush's headless trainer (ArthurBrussee/brush, apps/brush-cli;
# measured at its commit 8b7f5c6c). Optional: ST2DGS (our binary, default
# target/release/st2dgs-vk), SIDES ("200 400"), COUNTS ("10000 50000
# 100000"), CAMERAS (24), STEPS_<count> (the long run's steps; the short
# run takes a quarter). Writes
# OUT/results.jsonl (one line per engine and configuration) and prints
# the table (report.py).
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
root=$(cd "$here/../.." && pwd)
out=${1:-$root/target/peer}
peer=${PEER:?set PEER to the peer trainer binary}
ours=${ST2DGS:-$root/target/release/st2dgs-vk}
sides=${SIDES:-200 400}
counts=${COUNTS:-10000 50000 100000}
cameras=${CAMERAS:-24}
mkdir -p "$out"
results=$out/results.jsonl
: > "$results"
largest=$(tr ' ' '\n' <<< "$counts" | sort -n | tail -1)

steps_for() {  # steps of a run at $1 surfels
    local var="STEPS_$1"
    if [ -n "${!var:-}" ]; then echo "${!var}"; return; fi
    if [ "$1" -le 10000 ]; then echo 400; elif [ "$1" -le 50000 ]; then echo 200; else echo 120; fi
}

for side in $sides; do
    scene=$out/scene-$side
    if [ ! -f "$scene/transforms.json" ]; then
        # The cloud samples about a quarter of the ground-truth points.
        "$ours" synth --preset simple --format nerfstudio --frames 1 --cameras "$cameras" \
            --test-views 8 --width "$side" --height "$side" --pinhole \
            --gt-points $((5 * largest)) --out "$scene" > /dev/null
    fi
    for count in $counts; do
        steps=$(steps_for "$count")
        case=$out/$side-$count
        rm -rf "$case"
        python3 "$here/prepare.py" "$scene" "$count" "$case"
        # A short and a long run of each, evaluated at their ends: the
        # difference of their wall times is the steps alone, and their
        # PSNRs are two points of PSNR against time. A first short run of
        # each is not counted: it fills the shader caches (the peer also
        # autotunes its kernels for the sizes it meets, tens of seconds).
        for length in warm $((steps / 4)) "$steps"; do
            [ "$length" = warm ] && length=$((steps / 4)) && tag=warm || tag=$length
            echo "== $side px, $count splats, $length steps ($tag)"
            run=$case/$tag
            mkdir -p "$run"
            start=$(date +%s.%N)
            /usr/bin/time -f %M -o "$run/ours.rss" "$ours" train --data "$case/ours" \
                --out "$run/ours" --set init=points --set warmup_iterations="$length" \
                --set iterations=0 --set time_budget=0 --set max_side="$side" \
                --set densify_from=1000000000 --set opacity_reset_every=0 \
                --set mask_loss=false --set checkpoint_every=0 > "$run/ours.log" 2>&1
            middle=$(date +%s.%N)
            RUST_LOG=info /usr/bin/time -f %M -o "$run/peer.rss" "$peer" "$case/peer" \
                --total-train-iters "$length" --refine-every 1000000000 --growth-stop-iter 0 \
                --eval-every "$length" --export-every 1000000000 \
                --export-path "$run/peer-exports" > "$run/peer.log" 2>&1
            end=$(date +%s.%N)
            echo "{\"start\": $start, \"middle\": $middle, \"end\": $end}" > "$run/wall.json"
        done
        python3 "$here/report.py" collect "$case" "$side" "$count" $((steps / 4)) "$steps" >> "$results"
    done
done
python3 "$here/report.py" table "$results"

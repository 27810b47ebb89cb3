#!/bin/bash
# Independent single runs of one scene, each with its own Mach pilot, compared side by
# side (docs/ensembles.md, *Runs side by side*): seeds SEED0, SEED0+1, … SEED0+K−1,
# J runs at a time on one thread each, every run into OUT/sSEED; finished runs are
# kept (a second call adds what is missing: an interrupted batch loses only the runs in
# flight), then `sphturb merge --scatter` of every finished run into OUT/side-by-side.jsonl.
# Touch OUT/STOP to end the batch after the runs in flight.
# Usage: scripts/single-runs.sh OUT [K=8] [J=2] [SCENE=configs/paper-32-ma10-av.toml] [SEED0=1001]
#   extra stream options in STREAM_OPTS (default: --start 24 --lags 1 --stages global,acceleration)
set -eu
cd "$(dirname "$0")/.."
B=$(realpath -m "${BIN:-target/release/sphturb}")
OUT=$(realpath -m "$1")
K=${2:-8}
J=${3:-2}
SCENE=${4:-configs/paper-32-ma10-av.toml}
SEED0=${5:-1001}
OPTS=${STREAM_OPTS:---start 24 --lags 1 --stages global,acceleration}
mkdir -p "$OUT"
worker() {
    local w=$1 i s d
    for ((i = w; i < K; i += J)); do
        [ -e "$OUT/STOP" ] && return 0
        s=$((SEED0 + i))
        d=$OUT/s$s
        [ -e "$d/done" ] && continue
        rm -rf "$d"
        # shellcheck disable=SC2086
        if RAYON_NUM_THREADS=1 "$B" stream "$SCENE" --set seed=$s --set eos.mach_pilot=true \
            $OPTS --quiet --out "$d" >"$OUT/log.$s" 2>&1; then
            touch "$d/done"
        else
            echo "seed $s failed: $OUT/log.$s" >&2
        fi
    done
}
for ((w = 0; w < J; w++)); do worker $w & done
wait
mapfile -t runs < <(for d in "$OUT"/s*/done; do [ -e "$d" ] && dirname "$d"; done)
echo "${#runs[@]} finished runs" >&2
"$B" merge --scatter "${runs[@]}" >"$OUT/side-by-side.jsonl"
echo "$OUT/side-by-side.jsonl" >&2

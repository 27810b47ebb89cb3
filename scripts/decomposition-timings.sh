#!/bin/bash
# One run's box split over MPI ranks against threads, on one machine (issue 16):
#   whole     R = 1 process × T threads          sphturb run SCENE --threads T
#   ranks     R = 2 processes × T/2 threads each  mpirun -n 2 sphturb run SCENE --threads T/2
#   domains   2 domains in one process × T threads  sphturb run SCENE --domains 2 --threads T
# each REPEAT times, interleaved, on SCENE's first STEPS steps (no diagnostics in
# between: output.every_steps beyond the run). Prints per configuration the median
# wall time per step (the initial and final diagnostics excluded), process 0's pair
# passes (density + forces) and list rebuilds (with the migration, when decomposed)
# per step, and for the decomposed ones process 0's time in the transport's
# collectives (waits for the other rank included) and the f64 values its domain(s)
# sent per step (ghost fields and migrating particles), with the ghosts per domain
# at the end.
# Usage: BIN=path/to/sphturb(with --features mpi) scripts/decomposition-timings.sh \
#          [N=32] [STEPS=100] [REPEAT=3] [T=2] [SCENE=configs/paper-32-ma10-av.toml]
set -eu
cd "$(dirname "$0")/.."
B=$(realpath -m "${BIN:-target/release/sphturb}")
N=${1:-32}
STEPS=${2:-100}
REPEAT=${3:-3}
T=${4:-2}
SCENE=${5:-configs/paper-32-ma10-av.toml}
export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1
SETS=(--set "particles.n=$N" --set "time.max_steps=$STEPS" --set "output.every_steps=1000000"
      --set "output.every_time=" --timing)
OUT=$(mktemp -d)
for r in $(seq "$REPEAT"); do
    "$B" run "$SCENE" --threads "$T" "${SETS[@]}" | tail -1 > "$OUT/whole.$r"
    mpirun -n 2 --oversubscribe "$B" run "$SCENE" --threads $((T / 2 > 0 ? T / 2 : 1)) "${SETS[@]}" | tail -1 > "$OUT/ranks.$r"
    "$B" run "$SCENE" --domains 2 --threads "$T" "${SETS[@]}" | tail -1 > "$OUT/domains.$r"
done
python3 - "$OUT" "$N" "$STEPS" "$T" <<'EOF'
import json, sys, glob, statistics as st
out, n, steps, t = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4])
print(f"{n}^3, {steps} steps, {t} cores' worth of threads; medians of the repeats")
print("| configuration | wall per step (ms) | vs whole | passes (ms) | rebuilds (ms) | collectives (ms) | values sent per step | ghosts per domain | list rebuilds |")
print("|---|---|---|---|---|---|---|---|---|")
base = None
med = lambda f, runs: st.median(f(r) / r["steps"] for r in runs) * 1e3
for name in ["whole", "ranks", "domains"]:
    runs = [json.loads(open(f).read()) for f in sorted(glob.glob(f"{out}/{name}.*"))]
    per = med(lambda r: r["wall_s"] - r["timing_s"]["diagnostics"], runs)
    passes = med(lambda r: r["timing_s"]["density"] + r["timing_s"]["forces"], runs)
    rebuild = med(lambda r: r["timing_s"]["neighbours"], runs)
    base = base or per
    d = runs[0].get("decomposition")
    rebuilds = runs[0]["final"]["neighbour_rebuilds"] - 1
    if d:
        comm = med(lambda r: r["decomposition"]["communication_s"], runs)
        vals = (d["exchanged_values"] + d["migrated_values"]) / runs[0]["steps"]
        print(f"| {name} | {per:.1f} | {per / base:.2f} | {passes:.1f} | {rebuild:.1f} | {comm:.2f} | {vals:.0f} ({vals * 8 / 1e6:.2f} MB) | {d['ghosts']} | {rebuilds} |")
    else:
        print(f"| {name} | {per:.1f} | 1.00 | {passes:.1f} | {rebuild:.1f} | – | – | – | {rebuilds} |")
EOF
rm -rf "$OUT"

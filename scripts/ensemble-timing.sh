#!/usr/bin/env bash
# What an ensemble costs on this machine: 200 steps of the 32³ Ma-10 AV scene (fixed Δt),
# default stages, one member alone (2 threads and 1 thread), two members in one process
# (2 threads), and two MPI ranks of one thread each (the `mpi` feature's binary in $MPI_BIN).
# Prints wall seconds from each summary and the bytes one member shares per report.
# Usage: BIN=target/release/sphturb MPI_BIN=/path/to/mpi/sphturb scripts/ensemble-timing.sh
set -euo pipefail
BIN=${BIN:-target/release/sphturb}
MPI_BIN=${MPI_BIN:-}
SCENE=configs/paper-32-ma10-av.toml
SETS=(--set time.fixed_dt=0.018 --set time.max_steps=200 --set time.dynamical_times= --set time.end=1e9)
ARGS=(--lags 1,2,4,8 --every 50)
wall() { python3 -c 'import json,sys; s=[json.loads(l) for l in sys.stdin if "\"summary\"" in l][-1]; print(s["wall_s"], s.get("share_bytes_per_member", ""))'; }
echo "case wall_s share_bytes"
echo "single_2threads $("$BIN" stream "$SCENE" "${SETS[@]}" "${ARGS[@]}" --threads 2 | wall)"
echo "single_1thread $("$BIN" stream "$SCENE" "${SETS[@]}" "${ARGS[@]}" --threads 1 | wall)"
echo "ensemble2_inprocess_2threads $("$BIN" stream "$SCENE" "${SETS[@]}" "${ARGS[@]}" --threads 2 --ensemble 2 | wall)"
if [ -n "$MPI_BIN" ]; then
    echo "ensemble2_mpi_2ranks_x1thread $(OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1 mpirun -n 2 --oversubscribe "$MPI_BIN" stream "$SCENE" "${SETS[@]}" "${ARGS[@]}" --threads 1 --ensemble 2 | wall)"
fi

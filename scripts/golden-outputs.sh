#!/bin/bash
# Writes the outputs of a fixed set of commands, with wall-clock, cost and build fields
# removed, into DIR: run it with the build before and after a change that must not
# alter results (a refactor) and `diff -r` the two directories (only the binary name
# in the help texts may differ). Usage: BIN=path/to/sphturb scripts/golden-outputs.sh DIR
set -u
O=$(realpath -m "$1"); rm -rf "$O"; mkdir -p "$O"
cd "$(dirname "$0")/.."
B=$(realpath -m "${BIN:-target/release/sphturb}")
RD=${TMPDIR:-/tmp}/sphturb-golden-rd; rm -rf "$RD"
strip() { python3 -c '
import sys, json, re
BAD = re.compile(r"(wall|busy|_s$|elapsed|seconds|us_per|revision|rustc|rustflags|git|build|date|cost|per_s|rate_s|frame_build|eta|host)", re.I)
def clean(o):
    if isinstance(o, dict):
        return {k: clean(v) for k, v in o.items() if not BAD.search(k)}
    if isinstance(o, list):
        return [clean(v) for v in o]
    return o
for line in sys.stdin:
    line=line.strip()
    if not line: continue
    try: print(json.dumps(clean(json.loads(line)), sort_keys=True))
    except Exception: print(line)
'; }
$B check > $O/check_default.txt 2>&1
$B check configs/paper-32-ma10-av.toml > $O/check_av.txt 2>&1
$B run --set particles.n=12 --set time.dynamical_times= --set time.end=0.5 --threads 2 2>&1 | strip > $O/run_default.jsonl
$B run configs/paper-32-ma10-av.toml --set particles.n=12 --set time.dynamical_times= --set time.end=0.3 --threads 2 2>&1 | strip > $O/run_av.jsonl
$B stream --set particles.n=12 --set time.dynamical_times= --set time.end=0.5 --lags 1,2,4 --threads 2 2>&1 | strip > $O/stream_default.jsonl
$B stream configs/quick-16-ma1.toml --set time.dynamical_times= --set time.end=0.6 --lags 1,2,4 --inline --threads 2 2>&1 | strip > $O/stream_q16.jsonl
$B stream configs/quick-16-ma1.toml --set time.dynamical_times= --set time.end=0.6 --lags 1,2 --out $RD --threads 2 --quiet 2>&1 | strip > $O/stream_dir.jsonl
$B report $RD > $O/report.txt 2>&1
for f in $RD/*.jsonl; do strip < $f > $O/rd_$(basename $f); done
cp $RD/report.md $O/report.md 2>/dev/null
ls $RD > $O/rd_listing.txt
$B stream --set particles.n=8 --set time.dynamical_times= --set time.end=0.1 --lags 0 2>&1 | strip > $O/err_lags.txt
$B run --set particles.n=abc 2>&1 > $O/err_scene.txt
echo "rc=$?" >> $O/err_scene.txt
for c in run stream resume study reproduce report check; do $B $c --help > $O/help_$c.txt 2>&1; done
$B --help > $O/help.txt 2>&1
$B study configs/study-dt.toml --dry-run > $O/study_dry.txt 2>&1

#!/usr/bin/env bash
# Runs every fuzz target for SECONDS each (default 60) on its corpus, one after another,
# and prints one line per target: seconds, executions, result. Seed first with ./seed.sh.
# Extra arguments go to libFuzzer, e.g. `./run_all.sh 60 -rss_limit_mb=4096`.
set -uo pipefail
secs="${1:-60}"
shift || true
here="$(cd "$(dirname "$0")" && pwd)"
cd "$here"
mkdir -p logs
targets="${TARGETS:-tck trk vtk trx fiblet fiblet_crc fft nifti stats}"
cargo +nightly fuzz build || exit 1
status=0
for t in $targets; do
    mkdir -p "corpus/$t"
    cargo +nightly fuzz run "$t" -- -max_total_time="$secs" "$@" >"logs/$t.log" 2>&1
    rc=$?
    execs="$(grep -o 'Done [0-9]* runs' "logs/$t.log" | grep -o '[0-9]*' | tail -1)"
    if [ "$rc" -eq 0 ]; then
        result="no crash"
    else
        result="FAILED (rc $rc, see logs/$t.log and artifacts/$t/)"
        status=1
    fi
    printf '%-10s %5ss %12s execs  %s\n' "$t" "$secs" "${execs:-?}" "$result"
done
exit $status

#!/bin/sh
# Instructions per call of each hot path under callgrind (deterministic, unlike wall time on a
# shared machine): (Ir(ITERS) - Ir(0)) / ITERS of benches/profile.rs.
# Usage: scripts/callgrind_counts.sh [ITERS] [PATH...]   (after `cargo bench --bench profile --no-run`)
set -eu
iters=${1:-200}
[ $# -gt 0 ] && shift
paths=${*:-rnea crba aba regressor momentum_regressors momentum jacobian}
bin=${PROFILE_BIN:-$(ls -t "${CARGO_TARGET_DIR:-target}"/release/deps/profile-* | grep -v '\.d$' | head -1)}
tmp=$(mktemp -d)
ir() {
    valgrind --tool=callgrind --callgrind-out-file="$tmp/out" "$bin" "$1" "$2" "$3" 2>&1 \
        | sed -n 's/.*Collected : *\([0-9]*\).*/\1/p'
}
printf '%-22s %10s %10s\n' path ur5 panda
for p in $paths; do
    row=$(printf '%-22s' "$p")
    for r in ur5 panda; do
        a=$(ir "$p" "$r" 0)
        b=$(ir "$p" "$r" "$iters")
        row="$row $(printf '%10d' $(( (b - a) / iters )))"
    done
    echo "$row"
done
rm -rf "$tmp"

#!/bin/sh
# Prints the markdown tables of README's "Performance" section, each from the command named in
# its caption. Bench figures need an idle machine: on a loaded one timings spread by ±50 %, and
# only the ratios of the interleaved run and the callgrind instruction counts are repeatable.
# Usage: scripts/perf_table.sh [ratios] [callgrind] [ticks] [tickcounts] [io] [fleet]   (default: all)
set -eu
cd "$(dirname "$0")/.."
parts=${*:-ratios callgrind ticks tickcounts io fleet}
# Cargo's target directory, wherever CARGO_TARGET_DIR puts it.
target=${CARGO_TARGET_DIR:-target}
bin=$target/release/sensorless
panda=tests/fixtures/reference/urdf/panda.urdf
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
cargo build --release -q
for part in $parts; do
case $part in
ratios)
    echo '`cargo bench --features bench --bench dynamics -- NONE` (one interleaved run; ratio to the faster of dynibo 0.5.3 and Pinocchio 4.1):'
    echo
    cargo bench -q --features bench --bench dynamics -- NONE 2>/dev/null | awk '
        $1 == "ur5" || $1 == "panda" { r[$1 "," $2] = $7 }
        END {
            print "| sensorless / faster peer | RNEA | CRBA | ABA | regressor | frame Jacobian |"
            print "|---|---|---|---|---|---|"
            split("panda ur5", robots, " ")
            name["panda"] = "Panda (7 DOF)"; name["ur5"] = "UR5"
            for (k = 1; k <= 2; k++) {
                x = robots[k]
                printf "| %s | %s | %s | %s | %s | %s |\n", name[x], r[x ",rnea"], r[x ",crba"], \
                    r[x ",aba"], r[x ",regressor"], r[x ",jacobian"]
            }
        }'
    echo ;;
callgrind)
    echo '`scripts/callgrind_counts.sh` (instructions per call under callgrind, `benches/profile.rs`):'
    echo
    cargo bench -q --bench profile --no-run 2>/dev/null
    sh scripts/callgrind_counts.sh 200 rnea crba aba regressor jacobian | awk '
        NR == 1 { print "| instructions / call | UR5 | Panda |"; print "|---|---|---|"; next }
        { printf "| %s | %s | %s |\n", $1, $2, $3 }'
    echo ;;
ticks)
    echo "\`$bin bench $panda robots/ur5.urdf --lock panda_finger_joint1=0 --json\` (median thread-CPU ns per call):"
    echo
    "$bin" bench "$panda" robots/ur5.urdf --lock panda_finger_joint1=0 --json > "$tmp/bench.json"
    python3 - "$tmp/bench.json" <<'PY'
import json, sys
d = json.load(open(sys.argv[1]))
cols = ["rnea", "crba", "aba", "regressor", "jacobian", "observer_step",
        "observer_step_gradient_inertial", "observer_step_rls_base"]
print("| ns / call | " + " | ".join(cols) + " |")
print("|---" * (len(cols) + 1) + "|")
for robot, paths in d.items():
    print(f"| {robot} | " + " | ".join(f"{paths[c]:.0f}" if c in paths else "-" for c in cols) + " |")
PY
    echo ;;
tickcounts)
    ticks="observer_step observer_gradient_inertial observer_rls_base observer_fixed"
    echo "\`scripts/callgrind_counts.sh 200 $ticks\` (instructions per estimator tick under callgrind, \`benches/profile.rs\`):"
    echo
    cargo build -q --release --bench profile 2>/dev/null
    sh scripts/callgrind_counts.sh 200 $ticks | awk '
        NR == 1 { print "| instructions / tick | UR5 | Panda |"; print "|---|---|---|"; next }
        { printf "| %s | %s | %s |\n", $1, $2, $3 }'
    echo ;;
io)
    "$bin" simulate --urdf robots/ur5.urdf --out "$tmp/sim" --set sim.duration=60 > /dev/null 2>&1
    rows=$(($(wc -l < "$tmp/sim/log.csv") - 1))
    echo "\`/usr/bin/time $bin estimate --urdf robots/ur5.urdf --log log.csv --out out.csv\` on a $rows-row UR5 log (\`simulate --urdf robots/ur5.urdf --set sim.duration=60\`), CPU s (user + sys), three runs:"
    echo
    echo "| run | estimate | estimate --contacts |"
    echo "|---|---|---|"
    for k in 1 2 3; do
        a=$( { /usr/bin/time -f '%U %S' "$bin" estimate --urdf robots/ur5.urdf --log "$tmp/sim/log.csv" --out "$tmp/o.csv" 2>&1 >/dev/null; } | tail -1 | awk '{print $1 + $2}')
        c=$( { /usr/bin/time -f '%U %S' "$bin" estimate --urdf robots/ur5.urdf --contacts --log "$tmp/sim/log.csv" --out "$tmp/oc.csv" 2>&1 >/dev/null; } | tail -1 | awk '{print $1 + $2}')
        echo "| $k | $a | $c |"
    done
    echo ;;
fleet)
    n=${FLEET:-100}
    mkdir -p "$tmp/fleet"
    "$bin" simulate --urdf robots/ur5.urdf --out "$tmp/one" --set sim.duration=6 > /dev/null 2>&1
    for k in $(seq 1 "$n"); do cp "$tmp/one/log.csv" "$tmp/fleet/log$k.csv"; done
    echo "\`RAYON_NUM_THREADS=T $bin estimate --urdf robots/ur5.urdf --log DIR/ --out OUTDIR/\` over $n logs of 6 000 rows:"
    echo
    echo "| threads | wall s | CPU s |"
    echo "|---|---|---|"
    for t in 1 2; do
        w=$( { RAYON_NUM_THREADS=$t /usr/bin/time -f '%e %U %S' "$bin" estimate --urdf robots/ur5.urdf --log "$tmp/fleet" --out "$tmp/out$t" 2>&1 >/dev/null; } | tail -1)
        echo "$w" | awk -v t="$t" '{ printf "| %s | %s | %.2f |\n", t, $1, $2 + $3 }'
    done
    echo ;;
*) echo "unknown part $part" >&2; exit 2 ;;
esac
done

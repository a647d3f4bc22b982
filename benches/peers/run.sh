#!/usr/bin/env bash
# Side-by-side peer benchmark: the 2D dam break (1 m x 2 m column, 4 m x 3 m tank,
# ~10k particles) run with flot (DFSPH and WCSPH), salva2d 0.11 (DFSPHSolver),
# SPlisHSPlasH 2.19.0 (pysplishsplash, DFSPH, sim2D) and PySPH 1.0b2 (its own dam
# break, WCSPH), then a table with ratios; and WCSPH at 100k particles, flot against
# PySPH, over the first BIG_STEPS steps.
# Not part of the default tests. See README.md here.
#
#   benches/peers/run.sh                 # 0.5 s simulated, 1 thread each
#   UNTIL=0.25 THREADS=2 benches/peers/run.sh
#   SKIP="splishsplash pysph" benches/peers/run.sh   # skip peers (salva, splishsplash, pysph)
#   FLOT_SET="solver.relaxation=0.7" benches/peers/run.sh   # extra flot --set overrides
#   FLOT_WCSPH_SET="solver.density_method=continuity" benches/peers/run.sh  # WCSPH runs only
#   FLOT_DFSPH_SET="solver.relaxation=0.7" benches/peers/run.sh  # DFSPH runs only
#   ROUNDS=3 SKIP="splishsplash pysph" benches/peers/run.sh  # 3 rounds, median ratio
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
root="$(cd "$here/../.." && pwd)"
UNTIL="${UNTIL:-0.5}"
THREADS="${THREADS:-1}"
PARTICLES="${PARTICLES:-10000}"
BIG="${BIG:-100000}"         # particles of the WCSPH throughput comparison
BIG_STEPS="${BIG_STEPS:-100}"
SKIP="${SKIP:-}"
# Rounds of every run, one after the other; with more than one, each round goes to
# OUT/roundK and the DFSPH ratios' median over the rounds, and the ratio of each solver's
# fastest round, are printed at the end.
ROUNDS="${ROUNDS:-1}"
# Space-separated PATH=VALUE overrides for every flot run and bench (the peers are not
# changed), then for its WCSPH or DFSPH ones only (a WCSPH-only setting such as
# solver.density_method=continuity is refused by DFSPH).
flot_sets=()
for kv in ${FLOT_SET:-}; do flot_sets+=(--set "$kv"); done
wcsph_sets=("${flot_sets[@]}")
for kv in ${FLOT_WCSPH_SET:-}; do wcsph_sets+=(--set "$kv"); done
dfsph_sets=("${flot_sets[@]}")
for kv in ${FLOT_DFSPH_SET:-}; do dfsph_sets+=(--set "$kv"); done
NICE="${NICE:-nice -n 10}"
# Spacing from the column's area: 1 x 2 / dx^2 = PARTICLES.
DX="$(python3 -c "import math; print(math.sqrt(2.0 / $PARTICLES))")"
BIG_DX="$(python3 -c "import math; print(math.sqrt(2.0 / $BIG))")"
out="$(mktemp -d /tmp/flot-peers.XXXXXX)"
export RAYON_NUM_THREADS="$THREADS" OMP_NUM_THREADS="$THREADS"
GLD=/usr/lib/x86_64-linux-gnu/libGLdispatch.so.0

echo "== setup (results in $out)"
if [[ " $SKIP " != *" splishsplash "* ]]; then
  if [[ ! -e "$GLD" ]]; then
    sudo=""; [[ "$(id -u)" == 0 ]] || sudo="sudo"
    $sudo apt-get install -y libglvnd0
  fi
  if [[ ! -x "$here/.venv/bin/python" ]]; then
    python3 -m venv "$here/.venv"
  fi
  "$here/.venv/bin/pip" install -q "pysplishsplash==2.19.0"
fi
if [[ " $SKIP " != *" pysph "* ]]; then
  [[ -x "$here/.venv/bin/python" ]] || python3 -m venv "$here/.venv"
  # An sdist: Cython builds it (minutes, the first time); PySPH then compiles
  # each scheme's generated code with the system C compiler, during set-up.
  "$here/.venv/bin/pip" install -q "pysph==1.0b2"
fi
(cd "$root" && $NICE cargo build --release --locked -p flot-app)
if [[ " $SKIP " != *" salva "* ]]; then
  (cd "$here/salva" && $NICE cargo build --release --locked)
fi
flot="$root/target/release/flot"
timed() { # timed NAME CMD... : /usr/bin/time wall/CPU of the whole process into NAME.time
  local name="$1"; shift
  /usr/bin/time -f '{"process_wall":%e,"process_user":%U,"process_sys":%S}' -o "$out/$name.time" "$@"
}

measure() { # measure: every run of one round into $out
  for method in dfsph wcsph; do
    echo "== flot $method"
    if [[ "$method" == dfsph ]]; then sets=("${dfsph_sets[@]}"); else sets=("${wcsph_sets[@]}"); fi
    timed "flot-$method" $NICE "$flot" run dam-break --threads "$THREADS" \
      --set domain.width=4 --set "solver.spacing=$DX" --set "solver.method=$method" "${sets[@]}" \
      --until "$UNTIL" --every "$UNTIL" --out "$out/flot-$method" > "$out/flot-$method.log" 2>&1
  done
  echo "== flot bench sph (WCSPH particle-steps/s, 100 steps)"
  $NICE "$flot" bench sph --particles "$PARTICLES" --threads "$THREADS" --set domain.width=4 \
    "${wcsph_sets[@]}" --json > "$out/flot-bench-wcsph.json"
  $NICE "$flot" bench sph --particles "$PARTICLES" --threads "$THREADS" --set domain.width=4 \
    --set solver.method=dfsph "${dfsph_sets[@]}" --json > "$out/flot-bench-dfsph.json"

  if [[ " $SKIP " != *" salva "* ]]; then
    echo "== salva2d"
    timed salva $NICE "$here/salva/target/release/salva-peer" --spacing "$DX" --until "$UNTIL" \
      > "$out/salva.json"
  fi
  if [[ " $SKIP " != *" splishsplash "* ]]; then
    echo "== SPlisHSPlasH"
    LD_PRELOAD="$GLD" timed splishsplash $NICE "$here/.venv/bin/python" "$here/splishsplash.py" \
      --spacing "$DX" --until "$UNTIL" > "$out/splishsplash.log" 2>&1
    tail -n 1 "$out/splishsplash.log" > "$out/splishsplash.json"
  fi
  if [[ " $SKIP " != *" pysph "* ]]; then
    echo "== PySPH (WCSPH)"
    timed pysph $NICE "$here/.venv/bin/python" "$here/pysph_peer.py" --spacing "$DX" \
      --until "$UNTIL" --threads "$THREADS" > "$out/pysph.log" 2>&1
    tail -n 1 "$out/pysph.log" > "$out/pysph.json"
    echo "== WCSPH at $BIG particles, $BIG_STEPS steps: flot bench sph, PySPH"
    $NICE "$flot" bench sph --particles "$BIG" --threads "$THREADS" --set domain.width=4 \
      "${wcsph_sets[@]}" --steps "$BIG_STEPS" --json > "$out/flot-bench-wcsph-big.json"
    $NICE "$here/.venv/bin/python" "$here/pysph_peer.py" --spacing "$BIG_DX" --until 10 \
      --steps "$BIG_STEPS" --threads "$THREADS" > "$out/pysph-big.log" 2>&1
    tail -n 1 "$out/pysph-big.log" > "$out/pysph-big.json"
  fi
}

if [[ "$ROUNDS" == 1 ]]; then
  measure
  python3 "$here/summarize.py" "$out" "$THREADS"
else
  top="$out"; dirs=()
  for k in $(seq 1 "$ROUNDS"); do
    out="$top/round$k"; mkdir -p "$out"; dirs+=("$out")
    echo "== round $k of $ROUNDS"
    measure
    python3 "$here/summarize.py" "$out" "$THREADS"
  done
  python3 "$here/summarize.py" --rounds "${dirs[@]}"
fi

#!/usr/bin/env bash
# make demo: the main job of hdmap, end to end on this machine, needing nothing from ../shared.
# Usage: tools/demo.sh BUILD_DIR   (environment: DEMO_LENGTH_M, DEMO_BEAMS, DEMO_SEED, DEMO_KEEP=1,
#        DEMO_HTTP=1 to keep hdmapd running at the end for the review page, DEMO_HTTP_PORT)
#
#  1. starts hdmapd on an embedded store in a temp folder (auth off: a local demo; one in-process
#     worker);
#  2. simulates a drive of the base world with its true poses and builds the base map from it
#     (hdmapctl sim + map build), then creates the map on the server and imports it (map push);
#  3. simulates a drive of the *changed* world with moving actors and GNSS/INS noise, uploads it
#     (hdmapctl upload), and follows the processing job (jobs watch);
#  4. prints the change report scored against the simulator's truth (changes score), renders it
#     as a PNG (changes render), fetches the updated tiles (tiles fetch), prints the review page's
#     URL (docs/review.md; with DEMO_HTTP=1 it waits for Ctrl-C so you can open it), and stops the
#     server.
# The last line is a JSON summary.
set -euo pipefail
build="${1:-build/release}"
hdmapd="$build/server/hdmapd"
hdmapctl="$build/client/hdmapctl"
for b in "$hdmapd" "$hdmapctl"; do
  [ -x "$b" ] || { echo "demo: $b is missing: run 'make build' first" >&2; exit 2; }
done
length="${DEMO_LENGTH_M:-300}"
beams="${DEMO_BEAMS:-64}"
seed="${DEMO_SEED:-3}"
map="sim-map-s$seed"  # the map id the simulator writes into its logs
work="$(mktemp -d -t hdmap-demo.XXXXXX)"
pid=""
cleanup() {
  [ -n "$pid" ] && kill "$pid" 2>/dev/null || true
  if [ "${DEMO_KEEP:-0}" = 1 ]; then echo "demo: kept $work" >&2; else rm -rf "$work"; fi
}
trap cleanup EXIT
t0=$(date +%s)
step() { echo "demo [$(( $(date +%s) - t0 )) s]: $*"; }

cat > "$work/hdmap.yaml" <<YAML
server:
  listen: 127.0.0.1:0
  log_level: warn
http:
  listen: 127.0.0.1:${DEMO_HTTP_PORT:-0}
storage:
  root: $work/store
auth:
  enabled: false
workers:
  threads: 1
  score_truth_labels: true  # the simulator's logs carry per-point truth: score the dynamic filter
YAML
"$hdmapd" --config "$work/hdmap.yaml" --print-port > "$work/port" 2> "$work/hdmapd.log" &
pid=$!
for _ in $(seq 200); do [ -s "$work/port" ] && break; sleep 0.05; done
port="$(head -n1 "$work/port" 2>/dev/null || true)"
for _ in $(seq 100); do grep -q '^http ' "$work/port" && break; sleep 0.05; done
http_port="$(sed -n 's/^http //p' "$work/port")"
[ -n "$port" ] || { echo "demo: hdmapd did not start:" >&2; cat "$work/hdmapd.log" >&2; exit 1; }
ctl() { "$hdmapctl" --server "127.0.0.1:$port" "$@"; }
step "hdmapd listening on 127.0.0.1:$port (store $work/store)"

step "simulating the base drive ($length m, $beams beams, seed $seed) and building the base map"
"$hdmapctl" sim --scenario base --seed "$seed" --length-m "$length" --beams "$beams" --log-poses \
  --out "$work/base" > "$work/sim-base.txt"
"$hdmapctl" map build --log "$work/base/log.hdlog" --out "$work/basemap" --pose-source log \
  --projector "$work/base/map_projector_info.yaml" --map-id "$map" --voxel 0.1 --min-range 2 --no-sync \
  > "$work/build.txt"
tail -n 3 "$work/build.txt"
ctl map push "$work/basemap" --confirmations 1

step "simulating a drive of the changed world with moving actors (GNSS/INS noise, no poses)"
"$hdmapctl" sim --scenario changed+dynamic --seed "$seed" --drive-seed $((seed + 100)) --length-m "$length" \
  --beams "$beams" --out "$work/drive" > "$work/sim-drive.txt"
tail -n 3 "$work/sim-drive.txt"

step "uploading the drive log"
job="$(ctl --json upload "$work/drive/log.hdlog" --quiet | sed -n 's/.*"job_id": *"\([^"]*\)".*/\1/p')"
[ -n "$job" ] || { echo "demo: upload did not return a job id" >&2; exit 1; }
step "job $job: processing (register, dynamic, change, update)"
ctl jobs watch "$job"

step "change report scored against the simulator's truth"
ctl changes score --job "$job" --truth "$work/drive/changes.json"
score="$(ctl --json changes score --job "$job" --truth "$work/drive/changes.json")"
report="$(echo "$score" | sed -n 's/.*"report_id": *"\([^"]*\)".*/\1/p')"
png="$PWD/demo-changes.png"
ctl changes render "$report" --map "$map" --png "$png"
step "wrote $png"
ctl tiles fetch --map "$map" --cache "$work/client-cache"

step "review page: http://127.0.0.1:$http_port/ (the map, its change regions, review, jobs; docs/review.md)"
if [ "${DEMO_HTTP:-0}" = 1 ]; then
  step "DEMO_HTTP=1: hdmapd keeps running; open the page, press Ctrl-C (or Enter) to stop"
  trap 'echo' INT
  read -r _ || true
  trap - INT
fi

kill -TERM "$pid"
rc=0
wait "$pid" || rc=$?
pid=""
step "hdmapd stopped (exit code $rc)"
num() { echo "$score" | sed -n "s/.*\"$1\": *\([-0-9.e]*\).*/\1/p"; }
echo "{\"frames\": $(num frames), \"registered_frames\": $(num registered_frames), \"change_regions\": $(num change_regions), \"region_precision\": $(num region_precision), \"region_recall\": $(num region_recall), \"dynamic_sa\": $(num dynamic_sa), \"dynamic_da\": $(num dynamic_da), \"tiles_updated\": $(num tiles_updated), \"png\": \"$png\", \"server_exit_code\": $rc}"
[ "$rc" = 0 ]

#!/usr/bin/env bash
# make demo: the most complete real path that exists today, run end to end on this machine.
# Needs nothing from ../shared. Usage: tools/demo.sh BUILD_DIR
#
# Today (foundation + NDT engine): starts hdmapd on 127.0.0.1 (ephemeral port), asks it for its
# version and features through hdmapctl, and stops it with SIGTERM (graceful shutdown, exit 0).
# The drive-log upload -> job -> tiles -> change report path arrives with the server and
# workers issues; this script says so instead of pretending.
set -euo pipefail
build="${1:-build/release}"
hdmapd="$build/server/hdmapd"
hdmapctl="$build/client/hdmapctl"
for b in "$hdmapd" "$hdmapctl"; do
  [ -x "$b" ] || { echo "demo: $b is missing: run 'make build' first" >&2; exit 2; }
done
work="$(mktemp -d)"
trap 'kill "$pid" 2>/dev/null || true; rm -rf "$work"' EXIT

"$hdmapd" --listen 127.0.0.1:0 --print-port > "$work/port" 2> "$work/hdmapd.log" &
pid=$!
for _ in $(seq 100); do [ -s "$work/port" ] && break; sleep 0.05; done
port="$(head -n1 "$work/port")"
[ -n "$port" ] || { echo "demo: hdmapd did not start:" >&2; cat "$work/hdmapd.log" >&2; exit 1; }
echo "demo: hdmapd listening on 127.0.0.1:$port"
"$hdmapctl" --server "127.0.0.1:$port" server info
info="$("$hdmapctl" --json --server "127.0.0.1:$port" server info)"
kill -TERM "$pid"
wait "$pid"
rc=$?
echo "demo: hdmapd stopped with exit code $rc"
echo "demo: not yet built (later issues): simulator, drive-log upload, processing jobs, tiles, change reports"
echo "{\"server\": $info, \"server_exit_code\": $rc, \"complete_demo\": false}"

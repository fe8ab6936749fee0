#!/usr/bin/env bash
# A throw-away S3-compatible object store for the tests: OpenStack Swift with its s3api middleware
# (Debian's swift-proxy/object/container/account; it checks SigV4 signatures like AWS S3).
#
#   tools/s3-test.sh start DIR   configure one-replica rings under DIR (removed first), start the
#                                four servers on free 127.0.0.1 ports, write DIR/endpoint
#                                (http://127.0.0.1:PORT), DIR/access_key, DIR/secret_key, DIR/pids
#   tools/s3-test.sh stop DIR    stop them and remove DIR
#
# Credentials: tempauth user test:tester, secret "testing" (test data only). Region us-east-1.
# ctest starts and stops it as the fixture "s3" (tests/CMakeLists.txt).
set -euo pipefail

cmd="${1:-}"
dir="${2:-}"
[[ -n "$cmd" && -n "$dir" ]] || { echo "usage: $0 start|stop DIR" >&2; exit 2; }

stop() {
  if [[ -f "$dir/pids" ]]; then
    while read -r pid; do kill "$pid" 2>/dev/null || true; done <"$dir/pids"
    sleep 0.3
    while read -r pid; do kill -9 "$pid" 2>/dev/null || true; done <"$dir/pids"
  fi
  rm -rf "$dir"
}

free_port() {
  for _ in $(seq 1 50); do
    local p=$((20000 + RANDOM % 20000))
    if ! (exec 3<>"/dev/tcp/127.0.0.1/$p") 2>/dev/null; then echo "$p"; return; fi
  done
  echo "$0: no free port" >&2
  exit 1
}

case "$cmd" in
  start)
    command -v swift-proxy-server >/dev/null ||
      { echo "$0: swift-proxy-server not found: install swift-proxy (deploy/install-deps.sh)" >&2; exit 1; }
    stop
    mkdir -p "$dir/etc" "$dir/node/d1" "$dir/log" "$dir/run"
    user="$(id -un)"
    cat >"$dir/etc/swift.conf" <<EOF
[swift-hash]
swift_hash_path_suffix = hdmaptest
swift_hash_path_prefix = hdmaptest
[storage-policy:0]
name = Policy-0
default = yes
EOF
    declare -A port
    for s in account container object proxy; do port[$s]=$(free_port); done
    for s in account container object; do
      (cd "$dir/etc" && swift-ring-builder "$s.builder" create 10 1 1 >/dev/null &&
        swift-ring-builder "$s.builder" add "r1z1-127.0.0.1:${port[$s]}/d1" 100 >/dev/null &&
        swift-ring-builder "$s.builder" rebalance >/dev/null) || true
      [[ -f "$dir/etc/$s.ring.gz" ]] || { echo "$0: cannot build the $s ring" >&2; exit 1; }
      cat >"$dir/etc/$s-server.conf" <<EOF
[DEFAULT]
devices = $dir/node
mount_check = false
bind_ip = 127.0.0.1
bind_port = ${port[$s]}
workers = 0
user = $user
swift_dir = $dir/etc
log_level = WARNING
[pipeline:main]
pipeline = $s-server
[app:$s-server]
use = egg:swift#$s
EOF
    done
    cat >"$dir/etc/proxy-server.conf" <<EOF
[DEFAULT]
bind_ip = 127.0.0.1
bind_port = ${port[proxy]}
workers = 0
user = $user
swift_dir = $dir/etc
log_level = WARNING
[pipeline:main]
pipeline = catch_errors gatekeeper healthcheck proxy-logging cache listing_formats etag-quoter s3api tempauth copy slo dlo proxy-logging proxy-server
[app:proxy-server]
use = egg:swift#proxy
account_autocreate = true
[filter:tempauth]
use = egg:swift#tempauth
user_test_tester = testing .admin
[filter:s3api]
use = egg:swift#s3api
location = us-east-1
[filter:catch_errors]
use = egg:swift#catch_errors
[filter:gatekeeper]
use = egg:swift#gatekeeper
[filter:healthcheck]
use = egg:swift#healthcheck
[filter:proxy-logging]
use = egg:swift#proxy_logging
[filter:cache]
use = egg:swift#memcache
[filter:listing_formats]
use = egg:swift#listing_formats
[filter:etag-quoter]
use = egg:swift#etag_quoter
[filter:copy]
use = egg:swift#copy
[filter:slo]
use = egg:swift#slo
[filter:dlo]
use = egg:swift#dlo
EOF
    : >"$dir/pids"
    for s in account container object proxy; do
      "swift-$s-server" "$dir/etc/$s-server.conf" >"$dir/log/$s.log" 2>&1 &
      echo $! >>"$dir/pids"
    done
    for _ in $(seq 1 100); do
      if curl -fsS "http://127.0.0.1:${port[proxy]}/healthcheck" >/dev/null 2>&1; then break; fi
      sleep 0.1
    done
    curl -fsS "http://127.0.0.1:${port[proxy]}/healthcheck" >/dev/null ||
      { tail -n 20 "$dir"/log/*.log >&2; echo "$0: swift did not start" >&2; exit 1; }
    echo "http://127.0.0.1:${port[proxy]}" >"$dir/endpoint"
    echo "test:tester" >"$dir/access_key"
    echo "testing" >"$dir/secret_key"
    cat "$dir/endpoint"
    ;;
  stop)
    stop
    ;;
  *)
    echo "usage: $0 start|stop DIR" >&2
    exit 2
    ;;
esac

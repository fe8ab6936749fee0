#!/usr/bin/env bash
# A throw-away PostgreSQL 15 server for the tests (and for trying the PostgreSQL store by hand).
#
#   tools/pg-test.sh start DIR   initdb into DIR (removed first), start on 127.0.0.1 at a free port,
#                                create database "hdmap", write the connection URI to DIR/url
#   tools/pg-test.sh stop DIR    stop it and remove DIR
#   tools/pg-test.sh pause DIR   stop it, keeping its data (an outage)
#   tools/pg-test.sh resume DIR  start it again on the same port
#
# Trust authentication on 127.0.0.1 only, fsync off (test data; PG_FSYNC=on for benchmarks that
# compare durable commits), socket in DIR. Run as root, the
# server runs as the "postgres" user (initdb refuses root). The binaries come from Debian's
# postgresql-15 (deploy/apt-packages.txt). ctest starts and stops it as a fixture (tests/storage).
set -euo pipefail

cmd="${1:-}"
dir="${2:-}"
[[ -n "$cmd" && -n "$dir" ]] || { echo "usage: $0 start|stop|pause|resume DIR" >&2; exit 2; }
bin=/usr/lib/postgresql/15/bin
[[ -x "$bin/initdb" ]] || { echo "$0: $bin/initdb not found: install postgresql-15 (deploy/install-deps.sh)" >&2; exit 1; }

as_pg() {
  if [[ "$(id -u)" == 0 ]]; then runuser -u postgres -- "$@"; else "$@"; fi
}

case "$cmd" in
  start)
    if [[ -f "$dir/data/postmaster.pid" ]]; then as_pg "$bin/pg_ctl" -D "$dir/data" -m immediate stop >/dev/null 2>&1 || true; fi
    rm -rf "$dir"
    mkdir -p "$dir/data" "$dir/sock"
    [[ "$(id -u)" == 0 ]] && chown -R postgres: "$dir"
    as_pg "$bin/initdb" -D "$dir/data" -A trust -U postgres -E UTF8 --locale=C.UTF-8 >"$dir/initdb.log" 2>&1 ||
      { cat "$dir/initdb.log" >&2; exit 1; }
    durability="-c fsync=off -c synchronous_commit=off -c full_page_writes=off"
    [[ "${PG_FSYNC:-off}" == on ]] && durability="-c fsync=on -c synchronous_commit=on"
    port=""
    for _ in $(seq 1 20); do
      p=$((20000 + RANDOM % 20000))
      if ! (exec 3<>"/dev/tcp/127.0.0.1/$p") 2>/dev/null; then port=$p; break; fi
    done
    [[ -n "$port" ]] || { echo "$0: no free port" >&2; exit 1; }
    echo "-p $port -k $dir/sock -c listen_addresses=127.0.0.1 $durability -c max_connections=200" >"$dir/opts"
    as_pg "$bin/pg_ctl" -D "$dir/data" -l "$dir/data/server.log" -w -t 60 -o "$(cat "$dir/opts")" \
      start >/dev/null || { cat "$dir/data/server.log" >&2; exit 1; }
    as_pg "$bin/psql" -q -h 127.0.0.1 -p "$port" -U postgres -d postgres -c "CREATE DATABASE hdmap" >/dev/null
    echo "postgresql://postgres@127.0.0.1:$port/hdmap" >"$dir/url"
    cat "$dir/url"
    ;;
  stop)
    if [[ -f "$dir/data/postmaster.pid" ]]; then as_pg "$bin/pg_ctl" -D "$dir/data" -m fast -w stop >/dev/null || true; fi
    rm -rf "$dir"
    ;;
  pause)
    as_pg "$bin/pg_ctl" -D "$dir/data" -m fast -w stop >/dev/null
    ;;
  resume)
    as_pg "$bin/pg_ctl" -D "$dir/data" -l "$dir/data/server.log" -w -t 60 -o "$(cat "$dir/opts")" start >/dev/null ||
      { cat "$dir/data/server.log" >&2; exit 1; }
    ;;
  *)
    echo "usage: $0 start|stop|pause|resume DIR" >&2
    exit 2
    ;;
esac

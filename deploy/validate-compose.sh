#!/usr/bin/env bash
# Validates deploy/compose.yaml (the fleet stack) and deploy/compose.single.yaml (one service,
# embedded store) with Debian's docker-compose (no Docker engine needed, none runs on the CI
# machine: the image itself is not built in CI). Installs docker-compose without recommends (with
# them it would pull docker.io, containerd and runc). The fleet stack's secret files are made in a
# scratch copy when deploy/secrets/ does not exist (deploy/make-secrets.sh makes the real ones).
set -euo pipefail
cd "$(dirname "$0")"
if ! command -v docker-compose >/dev/null 2>&1; then
  SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends docker-compose > /dev/null
fi
docker-compose -f compose.single.yaml config -q
echo "validate-compose: deploy/compose.single.yaml is valid"
scratch="$(mktemp -d)"
trap 'rm -rf "$scratch"' EXIT
cp compose.yaml hdmap.fleet.yaml "$scratch/"
mkdir -p "$scratch/secrets"
for f in db_password db_url s3_secret tokens.yaml; do echo validate >"$scratch/secrets/$f"; done
docker-compose -f "$scratch/compose.yaml" config -q
# Every service of the stack is there, and no port is published beyond loopback.
services="$(docker-compose -f "$scratch/compose.yaml" config --services | sort | tr '\n' ' ')"
[[ "$services" == "bucket hdmap-worker hdmapd-a hdmapd-b minio postgres " ]] ||
  { echo "validate-compose: unexpected services: $services" >&2; exit 1; }
if docker-compose -f "$scratch/compose.yaml" config | grep -E '^\s+- (0\.0\.0\.0:)?[0-9]+:[0-9]+' >/dev/null; then
  echo "validate-compose: compose.yaml publishes a port beyond 127.0.0.1" >&2
  exit 1
fi
echo "validate-compose: deploy/compose.yaml is valid"

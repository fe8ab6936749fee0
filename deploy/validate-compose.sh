#!/usr/bin/env bash
# Validates deploy/compose.yaml (alone and with compose.postgres.yaml) with Debian's docker-compose (no Docker engine needed, none runs
# on the CI machine: the image itself is not built in CI). Installs docker-compose without
# recommends (with them it would pull docker.io, containerd and runc).
set -euo pipefail
cd "$(dirname "$0")"
if ! command -v docker-compose >/dev/null 2>&1; then
  SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends docker-compose > /dev/null
fi
docker-compose -f compose.yaml config -q
echo "validate-compose: deploy/compose.yaml is valid"
# The PostgreSQL override refuses to start without a password; give it one to validate.
HDMAP_DB_PASSWORD=validate docker-compose -f compose.yaml -f compose.postgres.yaml config -q
if docker-compose -f compose.yaml -f compose.postgres.yaml config -q 2>/dev/null; then
  echo "validate-compose: compose.postgres.yaml accepted a missing HDMAP_DB_PASSWORD" >&2
  exit 1
fi
echo "validate-compose: deploy/compose.yaml + compose.postgres.yaml are valid"

#!/usr/bin/env bash
# Validates deploy/compose.yaml with Debian's docker-compose (no Docker engine needed, none runs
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

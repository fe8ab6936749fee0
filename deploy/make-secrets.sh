#!/usr/bin/env bash
# Writes the fleet stack's secrets (deploy/compose.yaml) into deploy/secrets/, once: random
# PostgreSQL and MinIO passwords, the database URL that holds the first, and an admin API token
# (printed once; only its hash is stored in tokens.yaml). Existing files are kept.
set -euo pipefail
cd "$(dirname "$0")"
mkdir -p secrets
chmod 700 secrets
umask 077
rand() { head -c 24 /dev/urandom | base64 | tr -d '/+=' | head -c 32; }
[[ -f secrets/db_password ]] || rand >secrets/db_password
[[ -f secrets/db_url ]] || echo "postgresql://hdmap:$(cat secrets/db_password)@postgres:5432/hdmap" >secrets/db_url
[[ -f secrets/s3_secret ]] || rand >secrets/s3_secret
if [[ ! -f secrets/tokens.yaml ]]; then
  token="hdm_$(rand)"
  hasher="${HDMAPD:-hdmapd}"
  if ! command -v "$hasher" >/dev/null 2>&1; then hasher="$(dirname "$0")/../build/release/server/hdmapd"; fi
  hash="$(echo -n "$token" | "$hasher" --hash-token)"
  printf 'tokens:\n  - name: admin\n    role: admin\n    sha256: "%s"\n' "$hash" >secrets/tokens.yaml
  echo "admin token (shown once): $token"
fi
echo "secrets in $(pwd)/secrets"

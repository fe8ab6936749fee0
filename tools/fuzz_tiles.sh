#!/usr/bin/env bash
# Fuzzes the tile decoder with libFuzzer (clang 14 from Debian, hash check off so inputs reach
# the parser). New corpus entries go to tests/codec/corpus (commit the interesting ones: the
# ASan unit tests replay that folder). Usage: tools/fuzz_tiles.sh [SECONDS]
set -euo pipefail
cd "$(dirname "$0")/.."
secs="${1:-60}"
CC=clang CXX=clang++ cmake -S . -B build/fuzz -DCMAKE_BUILD_TYPE=RelWithDebInfo -DHDMAP_FUZZ=ON \
  -DHDMAP_BUILD_BENCH=OFF -DHDMAP_WERROR=OFF > /dev/null
cmake --build build/fuzz --target tile_fuzz -j "$(nproc)"
mkdir -p build/fuzz/findings
# rss/malloc limits turn huge allocations into findings instead of an OOM kill.
build/fuzz/tests/codec/tile_fuzz -max_total_time="$secs" -rss_limit_mb=2048 -malloc_limit_mb=1024 \
  -timeout=10 -artifact_prefix=build/fuzz/findings/ build/fuzz/corpus tests/codec/corpus

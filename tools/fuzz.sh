#!/usr/bin/env bash
# Runs one libFuzzer target (clang 14 from Debian, ASan + UBSan) over its committed corpus; new
# corpus entries go to build/fuzz/corpus/TARGET (commit the interesting ones to the target's
# folder: the replay tests run that folder in every build), findings to build/fuzz/findings/.
#   tools/fuzz.sh TARGET [SECONDS]      TARGET: tile | drive_log | upload_stream | projector_yaml | error_details | page_token
# Prints the libFuzzer summary (runs, coverage) at the end; docs/reliability.md records them.
set -euo pipefail
cd "$(dirname "$0")/.."
target="${1:?usage: tools/fuzz.sh tile|drive_log|upload_stream|projector_yaml|error_details|page_token [SECONDS]}"
secs="${2:-60}"
case "$target" in
  tile) corpus=tests/codec/corpus ;;
  drive_log | upload_stream | projector_yaml | error_details | page_token) corpus="tests/fuzz/corpus/$target" ;;
  *) echo "tools/fuzz.sh: unknown target '$target'" >&2; exit 2 ;;
esac
CC=clang CXX=clang++ cmake -S . -B build/fuzz -DCMAKE_BUILD_TYPE=RelWithDebInfo -DHDMAP_FUZZ=ON \
  -DHDMAP_BUILD_BENCH=OFF -DHDMAP_WERROR=OFF > /dev/null
cmake --build build/fuzz --target "${target}_fuzz" -j "$(nproc)"
bin=$(find build/fuzz/tests -name "${target}_fuzz" -type f -perm -u+x | head -1)
mkdir -p build/fuzz/findings "build/fuzz/corpus/$target"
# rss/malloc limits turn huge allocations into findings instead of an OOM kill.
"$bin" -max_total_time="$secs" -rss_limit_mb=2048 -malloc_limit_mb=1024 -timeout=10 -print_final_stats=1 \
  -artifact_prefix=build/fuzz/findings/ "build/fuzz/corpus/$target" "$corpus"

# The review page in a real browser: hdmapd with a simulated base map and a processed drive,
# driven through Debian's headless Chromium by review_page.mjs (playwright-core from npm, its
# lockfile beside it; deploy/install-deps.sh runs `npm ci` here).
hdmap_add_test(review_page_test
  SOURCES review_page_test.cpp
  DEPS hdmap::server hdmap::client hdmap::sim hdmap::import hdmap::codec hdmap::proto
  LABELS integration)
target_compile_definitions(review_page_test PRIVATE HDMAP_WEB_TEST_DIR="${CMAKE_CURRENT_SOURCE_DIR}")

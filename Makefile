# hdmap entry points. Everything goes through CMake presets (CMakePresets.json).
#   make test       install deps if missing, configure, build, run all tests (the CI command)
#   make demo       install, build, run the end-to-end demo
#   make bench      build and run the benchmarks (needs ../shared/data/real for the real pairs)
#   make test-asan  ASan+UBSan build running the unit tests
#   make format     clang-format every project source
JOBS ?= $(shell nproc)
CTEST_ARGS ?=

.PHONY: deps configure build test demo bench test-asan format clean

deps:
	@bash deploy/install-deps.sh

configure: deps
	@cmake --preset release > /dev/null

build: configure
	@cmake --build --preset release -j $(JOBS)

test: build
	@ctest --preset release -j $(JOBS) $(CTEST_ARGS)

demo: build
	@bash tools/demo.sh build/release

bench: build
	@build/release/tools/bench/hdmap-bench ndt

test-asan: deps
	@cmake --preset asan > /dev/null
	@cmake --build --preset asan -j $(JOBS)
	@ASAN_OPTIONS=detect_leaks=1 UBSAN_OPTIONS=print_stacktrace=1 ctest --preset asan -L unit -j $(JOBS) $(CTEST_ARGS)

format:
	@git ls-files '*.cpp' '*.hpp' | xargs clang-format -i --style=file

clean:
	@rm -rf build

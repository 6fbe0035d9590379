# granflow — the two quick-start commands (README):
#   make demo   installs what is needed, builds, runs the demo end to end and says where its outputs are
#   make test   installs what is needed, builds, runs the default test suite through ctest
# Other targets: build, test-sanitize (ASan+UBSan), test-slow, reproduction (RUNS=dir: the paper on the reduced
# model B, hours, resumable; regenerates docs/reproduction.md), fuzz, format, clean.
BUILD ?= build
JOBS ?= 2
# Warnings are errors in CI (CI=true), plain warnings elsewhere.
WERROR ?= $(if $(CI),ON,OFF)
DEMO_OUT ?= demo-output
RUNS ?= runs
FUZZ_SECONDS ?= 60

.PHONY: all deps build demo test test-slow test-sanitize reproduction fuzz format clean

all: build

deps:
	bash scripts/install-deps.sh

build: deps
	cmake -S . -B $(BUILD) -DCMAKE_BUILD_TYPE=Release -DGRANFLOW_WERROR=$(WERROR)
	cmake --build $(BUILD) -j$(JOBS)

demo: build
	bash scripts/demo.sh $(BUILD)/cli/granflow $(DEMO_OUT)

test: build
	ctest --test-dir $(BUILD) --output-on-failure -j$(JOBS) -LE slow

reproduction: build
	GRANFLOW=$(BUILD)/cli/granflow bash scripts/reproduction.sh $(RUNS)

test-slow: build
	ctest --test-dir $(BUILD) --output-on-failure -L slow

test-sanitize: deps
	cmake -S . -B $(BUILD)-asan -DCMAKE_BUILD_TYPE=Debug -DGRANFLOW_SANITIZE=ON -DGRANFLOW_WERROR=$(WERROR)
	cmake --build $(BUILD)-asan -j$(JOBS)
	ctest --test-dir $(BUILD)-asan --output-on-failure -j$(JOBS) -LE slow

# libFuzzer on the trajectory reader (clang). Corpus and crashes under $(BUILD)-fuzz/.
fuzz: deps
	cmake -S . -B $(BUILD)-fuzz -DCMAKE_BUILD_TYPE=RelWithDebInfo -DCMAKE_C_COMPILER=clang -DCMAKE_CXX_COMPILER=clang++ \
	  -DGRANFLOW_FUZZ=ON -DGRANFLOW_TESTS=OFF
	cmake --build $(BUILD)-fuzz -j$(JOBS) --target fuzz_trajectory_reader make_fuzz_seeds
	mkdir -p $(BUILD)-fuzz/corpus $(BUILD)-fuzz/crashes
	$(BUILD)-fuzz/tests/fuzz/make_fuzz_seeds $(BUILD)-fuzz/corpus
	cd $(BUILD)-fuzz/crashes && LSAN_OPTIONS=suppressions=$(CURDIR)/tests/fuzz/lsan.supp ASAN_OPTIONS=allocator_may_return_null=1 \
	  ../tests/fuzz/fuzz_trajectory_reader -max_total_time=$(FUZZ_SECONDS) -rss_limit_mb=4096 -timeout=30 \
	  ../corpus

format:
	clang-format -i $$(git ls-files '*.cpp' '*.hpp')

clean:
	rm -rf $(BUILD) $(BUILD)-asan $(BUILD)-fuzz $(DEMO_OUT)

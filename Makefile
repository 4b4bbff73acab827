# Thin wrapper over CMake (like neovim's): `make demo`, `make check`.
BUILD    ?= build
WERROR   ?= OFF
SANITIZE ?= OFF
TYPE     ?= RelWithDebInfo
CMAKE_ARGS ?=

.PHONY: all deps build demo check fuzz clean

all: build

deps:
	@scripts/deps

build: deps
	@cmake -S . -B $(BUILD) -G Ninja -DCMAKE_BUILD_TYPE=$(TYPE) \
		-DTRACKCAL_WERROR=$(WERROR) -DTRACKCAL_SANITIZE=$(SANITIZE) $(CMAKE_ARGS) >/dev/null
	@cmake --build $(BUILD)

demo: build
	@scripts/demo $(BUILD)

check: build
	@scripts/deps --test
	@cd $(BUILD) && ctest --output-on-failure --no-tests=error -j2

# Every libFuzzer harness for FUZZ_SECONDS each (default 10), regressions replayed first.
fuzz: deps
	@scripts/deps --test
	@tests/fuzz/run $(or $(FUZZ_SECONDS),10)

clean:
	rm -rf $(BUILD)

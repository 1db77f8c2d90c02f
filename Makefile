# splamd: the two set-up commands are `make demo` and `make test`; each installs what is missing,
# builds, then runs. Everything else here is a step of those two.
SHELL := /bin/bash
JOBS ?= $(shell nproc)
DEB_PACKAGES := build-essential cmake pkg-config git libeigen3-dev libspdlog-dev libfmt-dev \
  libusb-1.0-0-dev catch2 libtomlplusplus-dev nlohmann-json3-dev libbenchmark-dev zlib1g-dev \
  libsystemd-dev systemd dpkg-dev file python3
# make install: where `cmake --install` puts the tree (the unit, rules and config with it).
PREFIX ?= /usr/local

ifeq ($(SANITIZE),1)
  BUILD_DIR ?= build-asan
  CMAKE_FLAGS += -DCMAKE_BUILD_TYPE=Debug -DSPLAM_SANITIZE=address,undefined
  TEST_ENV := ASAN_OPTIONS=detect_leaks=1:abort_on_error=1 UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1
else ifeq ($(TSAN),1)
  BUILD_DIR ?= build-tsan
  CMAKE_FLAGS += -DCMAKE_BUILD_TYPE=RelWithDebInfo -DSPLAM_SANITIZE=thread
  TEST_ENV := TSAN_OPTIONS=halt_on_error=1:second_deadlock_stack=1
  # ThreadSanitizer runs the tests of the code that owns threads and shares memory.
  CTEST_FLAGS += -L '^(rt|drivers|hil_mocks)$$'
  # ThreadSanitizer needs its fixed memory layout; kernels with more ASLR entropy
  # (vm.mmap_rnd_bits > 28) break it ("unexpected memory mapping"), so run without ASLR where allowed.
  TEST_WRAP := $(shell setarch $$(uname -m) -R true 2>/dev/null && echo setarch $$(uname -m) -R)
else
  BUILD_DIR ?= build
endif
CTEST_FLAGS += --output-on-failure --timeout 900 -j $(JOBS)

.PHONY: logs all deps configure build test bench demo eval install package clean fuzz

all: build

deps:
	@missing=$$(for p in $(DEB_PACKAGES); do dpkg-query -W -f='$${Status}\n' $$p 2>/dev/null | grep -q 'install ok installed' || echo $$p; done); \
	if [ -z "$$missing" ]; then echo "deps: all Debian packages present"; \
	elif [ "$$(id -u)" = 0 ]; then echo "deps: installing $$missing"; \
	  apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $$missing; \
	else echo "deps: missing packages; run as root:"; \
	  echo "  apt-get update && apt-get install -y $$missing"; exit 1; fi

configure:
	@cmake -S . -B $(BUILD_DIR) $(CMAKE_FLAGS) > /dev/null

build: deps configure
	cmake --build $(BUILD_DIR) -j $(JOBS)

test: build
	cd $(BUILD_DIR) && $(TEST_ENV) $(TEST_WRAP) ctest $(CTEST_FLAGS)

bench: build
	@set -e; for b in $(BUILD_DIR)/bench/*; do [ -x "$$b" ] || continue; \
	  echo "== $$b"; "$$b" --benchmark_min_time=0.2; done

# The most complete end-to-end piece there is (see the README for what it runs).
demo: build
	@bash firmware_host/scripts/demo.sh $(BUILD_DIR)

# splam-offline over every CARMEN log of ../shared/data (scored where relations exist); the maps
# land in $(BUILD_DIR)/runs/maps. firmware_host/eval/maps/ keeps the copies the README quotes.
logs: build
	@bash firmware_host/scripts/run_all_logs.sh $(BUILD_DIR)/runs

# Seed sweeps and long runs (not in make test): exploration over seeds 1-10 in every world, with
# the localization-aware scoring and with new-area scoring alone; the table lands in
# $(BUILD_DIR)/eval/explore/table.md; then splamd --sim over the same seeds and worlds, through the
# real drivers: $(BUILD_DIR)/eval/daemon/table.md; then a 2 h soak (firmware_host/scripts/soak.sh):
# $(BUILD_DIR)/eval/soak/report.md; then whole explorations through faulty links
# (firmware_host/scripts/faults.sh): $(BUILD_DIR)/eval/faults/table.md. SEEDS="1 2" WORLDS="office"
# narrow the sweeps.
eval: build
	@bash firmware_host/scripts/eval_explore.sh $(BUILD_DIR) "$(or $(SEEDS),1 2 3 4 5 6 7 8 9 10)" "$(or $(WORLDS),corridors rotunda office twin-wards atrium)"
	@bash firmware_host/scripts/eval_daemon.sh $(BUILD_DIR) "$(or $(SEEDS),1 2 3 4 5 6 7 8 9 10)" "$(or $(WORLDS),corridors rotunda office twin-wards atrium)"
	@bash firmware_host/scripts/soak.sh $(BUILD_DIR)
	@bash firmware_host/scripts/faults.sh $(BUILD_DIR)

# The executables, configs, systemd unit, udev rules and sysusers entry under $(PREFIX) (the config
# in $(PREFIX)/etc/splamd, /etc/splamd for PREFIX=/usr); systemd/README.md says how to enable it.
install: build
	cmake --install $(BUILD_DIR) --prefix $(PREFIX)

# The Debian package, $(BUILD_DIR)/splamd_<version>_amd64.deb (cmake/packaging.cmake).
package: build
	cd $(BUILD_DIR) && cpack -G DEB

# libFuzzer over the byte parsers and file loaders (docs/fuzzing.md): clang in build-fuzz, the
# product's g++ build untouched. Each target runs FUZZ_SECONDS; FUZZ_TARGETS="arcos scip" narrows.
FUZZ_SECONDS ?= 30
FUZZ_PACKAGES := clang libclang-rt-14-dev llvm
fuzz: deps
	@missing=$$(for p in $(FUZZ_PACKAGES); do dpkg-query -W -f='$${Status}\n' $$p 2>/dev/null | grep -q 'install ok installed' || echo $$p; done); \
	if [ -z "$$missing" ]; then :; \
	elif [ "$$(id -u)" = 0 ]; then echo "fuzz: installing $$missing"; \
	  apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $$missing; \
	else echo "fuzz: missing packages; run as root:"; echo "  apt-get update && apt-get install -y $$missing"; exit 1; fi
	@bash tests/fuzz/run_fuzz.sh build-fuzz $(FUZZ_SECONDS) $(JOBS) "$(FUZZ_TARGETS)"

clean:
	rm -rf build build-asan build-tsan

# PHSB VCU: entry points. `make help` lists them.
SHELL := /bin/bash
VENV := .venv
PY := $(VENV)/bin/python
BUILD := build
HOST := $(BUILD)/host
CORE := firmware/vcu_c/core
HYPOTHESIS_PROFILE ?= ci

.PHONY: help setup gen check-gen build cross mcu-test hil format lint coverage sanitize fuzz fuzz-long prove regress regress-baseline test test-long bench demo paper mutation clean

C_SOURCES = $(shell git ls-files 'firmware/*.c' 'firmware/*.h' | grep -v '/gen/')

help: ## list the targets
	@grep -E '^[a-z-]+:.*## ' $(MAKEFILE_LIST) | awk -F':.*## ' '{printf "  make %-10s %s\n", $$1, $$2}'

setup: ## install system packages (apt) and the Python venv, once
	@tools/setup.sh

gen: setup ## regenerate the firmware codec (from pyhil/can/phsb.dbc) and tables (from pyhil/plant/data/)
	$(PY) -m pyhil.codegen.dbc_c
	$(PY) -m pyhil.codegen.tables

check-gen: setup ## fail if the generated firmware files are stale
	$(PY) -m pyhil.codegen.dbc_c --check
	$(PY) -m pyhil.codegen.tables --check

build: setup ## build the core library, libvcu.so and vcu_replay (build/host)
	@cmake -S firmware -B $(HOST) -DCMAKE_BUILD_TYPE=Release -DPython3_EXECUTABLE=$(abspath $(PY)) >/dev/null
	@cmake --build $(HOST) -j2

cross: setup ## build the core for Cortex-M4 and M0+ (arm-none-eabi), print sizes
	@command -v arm-none-eabi-gcc >/dev/null || { echo "cross: arm-none-eabi-gcc missing: apt-get install gcc-arm-none-eabi libnewlib-arm-none-eabi" >&2; exit 1; }
	@for cpu in cortex-m4 cortex-m0plus; do \
	  cmake -S firmware -B $(BUILD)/$$cpu -DCMAKE_TOOLCHAIN_FILE=cmake/arm-none-eabi.cmake \
	    -DVCU_CPU=$$cpu --no-warn-unused-cli -DCMAKE_BUILD_TYPE=Release -DPython3_EXECUTABLE=$(abspath $(PY)) >/dev/null && \
	  { cmake --build $(BUILD)/$$cpu -j2 >$(BUILD)/$$cpu.log 2>&1 || { cat $(BUILD)/$$cpu.log; exit 1; }; } && \
	  { grep check_core $(BUILD)/$$cpu.log || true; } && \
	  echo "$$cpu core (text = flash: code + const tables; data + bss = RAM; the vcu_t is the caller's):"; echo "   text    data     bss"; \
	  arm-none-eabi-size -t $(BUILD)/$$cpu/libvcu_core.a | tail -1 | awk '{printf "%7d %7d %7d\n", $$1, $$2, $$3}'; \
	done
	@echo "MCU image (golden-vector runner, Cortex-M4; bss holds the static vcu_t and I/O buffers):"
	@arm-none-eabi-size $(BUILD)/cortex-m4/vcu_golden_mcu.elf

mcu-test: build cross ## the core on an emulated Cortex-M4 (QEMU mps2-an386), bit for bit against the host
	@command -v qemu-system-arm >/dev/null || { echo "mcu-test: qemu-system-arm missing: apt-get install qemu-system-arm" >&2; exit 1; }
	$(PY) -m pyhil golden

format: ## clang-format the firmware sources (.clang-format)
	clang-format -i $(C_SOURCES)

lint: setup ## ruff on Python; clang-format, cppcheck and MISRA C:2012 (cppcheck's addon) on the firmware
	$(VENV)/bin/ruff check pyhil tests firmware/tools
	clang-format --dry-run --Werror $(C_SOURCES)
	cppcheck --quiet --error-exitcode=1 --std=c99 --enable=warning,style,performance,portability \
	  --inline-suppr --suppress=missingIncludeSystem -I $(CORE) -I $(CORE)/gen $(CORE) firmware/vcu_c/port firmware/vcu_c/test
	$(PY) firmware/tools/misra.py

COVERAGE_MIN ?= 95
COVERAGE_BRANCH_MIN ?= 95

coverage: build ## pytest against a gcov-instrumented libvcu.so; gate: 95 % of core lines and of branches
	@cmake -S firmware -B $(BUILD)/coverage -DVCU_COVERAGE=ON -DCMAKE_BUILD_TYPE=Debug \
	  -DPython3_EXECUTABLE=$(abspath $(PY)) >/dev/null
	@cmake --build $(BUILD)/coverage -j2 --target vcu >/dev/null
	@find $(BUILD)/coverage -name '*.gcda' -delete
	PYHIL_LIBVCU=$(abspath $(BUILD)/coverage/libvcu.so) $(PY) -m pytest -q --hypothesis-profile=$(HYPOTHESIS_PROFILE)
	$(VENV)/bin/gcovr --root firmware --filter 'firmware/vcu_c/core/' --exclude '.*/gen/.*' \
	  --object-directory $(BUILD)/coverage --fail-under-line $(COVERAGE_MIN) --fail-under-branch $(COVERAGE_BRANCH_MIN) \
	  --print-summary --output $(BUILD)/coverage/coverage.txt $(BUILD)/coverage

# The core's tests again against an ASan + UBSan libvcu.so (gcc's runtime, preloaded
# into Python, whose own leaks are not the core's); tests/test_sanitize.py proves the
# build reports a deliberate overflow and misaligned access.
# Fewer hypothesis examples than coverage runs (dev: 50): the point is memory and UB
# errors on the paths the suites take, not another search; test-long raises it too.
SANITIZE_PROFILE ?= $(if $(filter long,$(HYPOTHESIS_PROFILE)),long,dev)
SANITIZE_TESTS = tests/test_rules.py tests/test_faults.py tests/test_stateful.py tests/test_e2e.py \
  tests/test_codec.py tests/test_sanitize.py $(wildcard tests/test_safety.py)

sanitize: setup ## the core's pytest suites against an ASan+UBSan libvcu.so (build/asan)
	@cmake -S firmware -B $(BUILD)/asan -DVCU_SANITIZE=ON -DCMAKE_C_COMPILER=gcc -DCMAKE_BUILD_TYPE=Debug \
	  -DPython3_EXECUTABLE=$(abspath $(PY)) >/dev/null
	@cmake --build $(BUILD)/asan -j2 --target vcu >/dev/null
	PYHIL_LIBVCU=$(abspath $(BUILD)/asan/libvcu.so) PYHIL_EXPECT_SANITIZERS=1 ASAN_OPTIONS=detect_leaks=0 \
	  LD_PRELOAD=$$(gcc -print-file-name=libasan.so) $(PY) -m pytest -q --hypothesis-profile=$(SANITIZE_PROFILE) \
	  $(SANITIZE_TESTS)

# make fuzz: each harness of FUZZ_TARGETS for FUZZ_SECONDS (or FUZZ_RUNS executions); CI
# runs those of FUZZ_TARGETS_CI for FUZZ_CI_SECONDS. FUZZ_WAIVE=R7,... looks past
# violations of rules already reported (firmware/fuzz/README.md); empty, every
# violation fails.
FUZZ_SECONDS ?= 60
FUZZ_RUNS ?=
FUZZ_CI_SECONDS ?= 15
FUZZ_WAIVE ?=
FUZZ_TARGETS ?= frames calib safety
FUZZ_LEAN ?=
# make test's short fuzz run: all three harnesses.
FUZZ_TARGETS_CI ?= frames calib safety

fuzz: setup ## libFuzzer on frames + 10 ms task, on the calibration, and on the safety layer's hooks with arbitrary proposals; rules checked every step (FUZZ_SECONDS=60 each)
	@FUZZ_SECONDS=$(FUZZ_SECONDS) FUZZ_RUNS=$(FUZZ_RUNS) FUZZ_WAIVE=$(FUZZ_WAIVE) FUZZ_TARGETS="$(FUZZ_TARGETS)" \
	  FUZZ_LEAN=$(FUZZ_LEAN) firmware/fuzz/run.sh

fuzz-long: setup ## the long run: each harness of FUZZ_TARGETS to 10 M clean executions on the current sources, resumable (build/fuzz-long/ledger.tsv), lean build, nice 19 (hours)
	@FUZZ_OUT=build/fuzz-long FUZZ_GOAL=10000000 FUZZ_LEAN=1 FUZZ_WAIVE=$(FUZZ_WAIVE) FUZZ_TARGETS="$(FUZZ_TARGETS)" \
	  nice -n 19 firmware/fuzz/run.sh

prove: setup ## Frama-C over the core: EVA 0 alarms for any calls, calibration, frames (firmware/prove/eva_main.c); WP proves every ACSL contract (the safety rules, the E2E helpers; firmware/prove/wp.opts)
	$(PY) -m pyhil prove

regress: build ## the in-process regression suite (scenarios/regression, sim bus, parallel): JUnit, Markdown, HTML in results/regress
	$(PY) -m pyhil regress scenarios/regression --out results/regress/regression

regress-baseline: build ## record the baselines of scenarios/regression and of the vcan suite scenarios/hil (in sim) after an intended behaviour change (review the diff)
	$(PY) -m pyhil regress scenarios/regression --out results/regress/regression --update-baseline
	$(PY) -m pyhil regress scenarios/hil --out results/regress/hil --update-baseline

test: build cross mcu-test check-gen lint prove coverage sanitize regress ## everything: builds, MCU vectors, generated files, lint, EVA proof, pytest (coverage gate, sanitizers), the in-process regression suite, short fuzz, HIL on vcan
	@$(MAKE) --no-print-directory fuzz FUZZ_SECONDS=$(FUZZ_CI_SECONDS) FUZZ_RUNS= FUZZ_TARGETS="$(FUZZ_TARGETS_CI)"
	@tools/hil.sh

test-long: ## the tests with many more hypothesis examples
	$(MAKE) test HYPOTHESIS_PROFILE=long

hil: build ## the main job: the HIL regression on vcan0 (made here, or in a QEMU VM), report in results/hil
	@tools/hil.sh

demo: build ## a scripted drive through every energy and work mode, printing the decisions
	$(PY) -m pyhil demo

paper: build ## the paper's runs (section 6) with reports in results/, and Table 3
	$(PY) -m pyhil run scenarios/paper_3x_ccbc_10Ah.toml --out results/paper_3x
	$(PY) -m pyhil run scenarios/paper_3x_ccbc_10Ah.toml --bus sim --out results/paper_3x_sim
	$(PY) -m pyhil run scenarios/paper_19x_ccbc_72Ah.toml --out results/paper_19x
	$(PY) -m pyhil compare results/paper_3x results/paper_3x_sim

bench: build cross ## instructions per step (callgrind), rig speed per CCBC (ideal, sim), ARM sizes
	$(PY) -m pyhil bench

MUTATION_MAX ?=

mutation: setup ## mutation testing of strategy and safety code (tools/mutation.toml): score, survivors; MUTATION_MAX=N samples
	$(PY) -m pyhil mutation $(if $(MUTATION_MAX),--max $(MUTATION_MAX)) --out results/mutation

clean: ## remove build outputs (keeps .venv)
	rm -rf $(BUILD)

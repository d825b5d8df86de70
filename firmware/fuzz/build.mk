# Builds the fuzz harnesses (run.sh calls this; `make -f firmware/fuzz/build.mk` from
# the repository root works too). Two flavours of the core:
#  - fuzz: libFuzzer coverage + ASan + UBSan in trap mode. UBSan's runtime handlers
#    cost about 3x the executions per second under coverage instrumentation; a trap
#    still stops the run at the first UB and libFuzzer keeps the input;
#  - diag: ASan + UBSan with the runtime (messages with the check and the line), for
#    the replay binaries and the self-test.
# The harness's own files carry no coverage instrumentation (the fuzzer steers by the
# core's coverage, and the model's branches only mirror the core's) but are built
# with ASan and UBSan. Nothing is recovered from: -fno-sanitize-recover=all.
# FUZZ_LEAN=1 (long runs): the core without comparison tracing (trace-cmp), which
# takes about half of an execution's time in fuzz_frames; the edge coverage that
# steers the fuzzer stays, only the hints for magic values go. Its own object
# directory, so the two flavours never mix.
OUT ?= build/fuzz
FUZZ_LEAN ?=
CC := clang
CORE := firmware/vcu_c/core
FUZZ := firmware/fuzz
CORE_SRC := $(wildcard $(CORE)/vcu_*.c) $(wildcard $(CORE)/gen/*.c)
HEADERS := $(wildcard $(CORE)/*.h $(CORE)/gen/*.h $(FUZZ)/*.h)
WARN := -Wall -Wextra -Werror -pedantic -Wconversion -Wsign-conversion -Wshadow -Wstrict-prototypes \
        -Wmissing-prototypes
BASE := -std=c99 -g -O2 -fno-omit-frame-pointer -fno-sanitize-recover=all -I$(CORE) $(WARN)
SAN := -fsanitize=address,undefined
FUZZ_CFLAGS := $(BASE) -fsanitize=fuzzer-no-link,address,undefined -fsanitize-trap=undefined
FLAVOUR := fuzz
ifneq ($(FUZZ_LEAN),)
FUZZ_CFLAGS += -fno-sanitize-coverage=trace-cmp
FLAVOUR := lean
endif
DIAG_CFLAGS := $(BASE) $(SAN)

core_obj = $(patsubst %.c,$(OUT)/obj/$(1)/%.o,$(notdir $(CORE_SRC)))
FUZZ_CORE := $(call core_obj,$(FLAVOUR))
# The binaries keep their names in both flavours: a stamp per flavour, the other's
# removed, relinks them when the flavour changes.
STAMP := $(OUT)/flavour-$(FLAVOUR).stamp
DIAG_CORE := $(call core_obj,diag)
H := $(OUT)/obj/harness

BINS := $(OUT)/fuzz_frames $(OUT)/fuzz_calib $(OUT)/fuzz_frames_replay $(OUT)/fuzz_calib_replay \
        $(OUT)/fuzz_selftest $(OUT)/fuzz_safety $(OUT)/fuzz_safety_replay $(OUT)/fuzz_safety_selftest
all: $(BINS)

vpath %.c $(CORE) $(CORE)/gen
$(OUT)/obj/$(FLAVOUR)/%.o: %.c $(HEADERS)
	@mkdir -p $(@D)
	$(CC) $(FUZZ_CFLAGS) -c $< -o $@
$(OUT)/obj/diag/%.o: %.c $(HEADERS)
	@mkdir -p $(@D)
	$(CC) $(DIAG_CFLAGS) -c $< -o $@
$(H)/%.o: $(FUZZ)/%.c $(HEADERS)
	@mkdir -p $(@D)
	$(CC) $(DIAG_CFLAGS) -c $< -o $@

$(STAMP):
	@mkdir -p $(@D)
	@rm -f $(OUT)/flavour-*.stamp
	@touch $@
$(OUT)/fuzz_%: $(H)/fuzz_%.o $(H)/fuzz_vcu.o $(FUZZ_CORE) $(STAMP)
	$(CC) -fsanitize=fuzzer,address,undefined $(filter %.o,$^) -o $@
$(OUT)/fuzz_%_replay: $(H)/fuzz_%.o $(H)/fuzz_vcu.o $(H)/replay_main.o $(DIAG_CORE)
	$(CC) $(SAN) $^ -o $@
$(OUT)/fuzz_selftest: $(H)/fuzz_selftest.o $(H)/fuzz_vcu.o $(DIAG_CORE)
	$(CC) $(SAN) $^ -o $@
# fuzz_safety: the safety layer's hooks with its own oracle (no frame model: explicit
# rules instead of the patterns above, which link fuzz_vcu.o).
$(OUT)/fuzz_safety: $(H)/fuzz_safety.o $(FUZZ_CORE) $(STAMP)
	$(CC) -fsanitize=fuzzer,address,undefined $(filter %.o,$^) -o $@
$(OUT)/fuzz_safety_replay: $(H)/fuzz_safety.o $(H)/replay_main.o $(DIAG_CORE)
	$(CC) $(SAN) $^ -o $@
$(OUT)/fuzz_safety_selftest: $(H)/fuzz_safety_selftest.o $(H)/fuzz_safety.o $(DIAG_CORE)
	$(CC) $(SAN) $^ -o $@

.PHONY: all

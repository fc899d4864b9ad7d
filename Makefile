# handeyed: top-level Makefile.
#
# Plain make, generated dependency files (-MMD -MP), warnings as errors.
# Every generated file goes below $(B) (default build/). Each module adds its
# own rules in its module.mk; sources are picked up by wildcard so that adding
# a file needs no Makefile edit.
#
#   make deps     install the Debian 12 packages (idempotent, needs root)
#   make          libraries, build/bin/{handeye,handeyed,handeyectl}, LCM jar
#   make test     every Check suite (fork mode) and end-to-end test, one summary
#   make bench    benchmarks, printed as tables
#   make asan     the same tests under ASan+UBSan (build in build/asan)
#   make fuzz     libFuzzer targets of the device parsers (clang)
#   make demo     simulate a session, run the daemon, calibrate now, print result
#   make install  DESTDIR-aware install

B        ?= build
SAN      ?=
PREFIX   ?= /usr/local
DESTDIR  ?=

CC       ?= cc
CXX      ?= c++
OPT      ?= -O2
# Debug information, compressed (-gz): Eigen and Ceres templates make it most
# of every binary, and each test links the libraries statically.
DEBUG    ?= -g -gz
WARN      = -Wall -Wextra -Werror -Wno-unused-parameter
CPPFLAGS += -I. -Isolver -Idrivers -Idaemon -I$(B)/gen -I$(B)/gen/lcm -I/usr/include/eigen3 \
	    -I/usr/include/opencv4 -D_GNU_SOURCE -DEIGEN_MPL2_ONLY
CFLAGS   += -std=gnu11 $(OPT) $(DEBUG) $(WARN) -MMD -MP -pthread
CXXFLAGS += -std=gnu++17 $(OPT) $(DEBUG) $(WARN) -Wno-sign-compare -Wno-maybe-uninitialized -MMD -MP -pthread
LDFLAGS  += -pthread $(filter -gz%,$(DEBUG))

ifeq ($(SAN),1)
SANFLAGS  = -fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=undefined
CFLAGS   += $(SANFLAGS)
CXXFLAGS += $(SANFLAGS)
LDFLAGS  += $(SANFLAGS)
endif

OPENCV_LIBS = -lopencv_calib3d -lopencv_features2d -lopencv_flann -lopencv_video \
	      -lopencv_imgcodecs -lopencv_imgproc -lopencv_core
CERES_LIBS  = -lceres -lglog -lgflags
EXT_LIBS    = $(CERES_LIBS) $(OPENCV_LIBS) -llcm -lglib-2.0 -lusb-1.0 -lhidapi-libusb \
	      -lsystemd -linih -lpcap -lturbojpeg -lstdc++ -lm
CHECK_LIBS  = -lcheck_pic -lsubunit -lrt -lm

# Libraries, in link order (a library may use those after it).
LIB_SIM     = $(B)/lib/libhesim.a
LIB_SOLVER  = $(B)/lib/libhesolver.a
LIB_DRIVERS = $(B)/lib/libhedrivers.a
LIB_DAEMON  = $(B)/lib/libhedaemon.a
ALL_LIBS    = $(LIB_DAEMON) $(B)/lib/libhereport.a $(LIB_SIM) $(LIB_SOLVER) $(LIB_DRIVERS)
LINK_LIBS   = -Wl,--start-group $(ALL_LIBS) -Wl,--end-group

BINS =

.PHONY: all deps test bench benches bench-peers asan fuzz demo install clean format check-format
# Objects made through pattern chains are kept (no intermediate-file deletion).
# (-Wno-maybe-uninitialized above: GCC 12 false positives inside Eigen's fixed-size solvers.)
.SECONDARY:
all:

# $(call objs,SOURCES) -> object paths below $(B)/obj
objs = $(patsubst %,$(B)/obj/%.o,$(basename $(1)))

# Objects are written to a temporary name and renamed, so that two makes
# sharing one build directory never see a half-written object.
$(B)/obj/%.o: %.c
	@mkdir -p $(@D)
	$(CC) $(CPPFLAGS) $(CFLAGS) -MF $(@:.o=.d) -MT $@ -c $< -o $@.$$$$.tmp && mv -f $@.$$$$.tmp $@

$(B)/obj/%.o: %.cc
	@mkdir -p $(@D)
	$(CXX) $(CPPFLAGS) $(CXXFLAGS) -MF $(@:.o=.d) -MT $@ -c $< -o $@.$$$$.tmp && mv -f $@.$$$$.tmp $@

# $(call archive) : rebuild $@ from $^ atomically.
archive = @mkdir -p $(@D); rm -f $@.$$$$.tmp && $(AR) rcs $@.$$$$.tmp $^ && mv -f $@.$$$$.tmp $@

# `make fuzz`: clang libFuzzer targets (with ASan and UBSan) of every parser
# of outside input: the tracker protocols (drivers/fuzz.mk) and the LCM types
# as the daemon decodes them (daemon/fuzz.mk). Each fragment adds NAME to
# FUZZ_TARGETS with rules for $(FUZZ_DIR)/fuzz_NAME and
# $(FUZZ_DIR)/seeds_NAME/.made. Each runs FUZZ_SECONDS (default 60), or
# FUZZ_RUNS executions when that is set; crashes go to $(FUZZ_DIR)/crash-*
# and fail the target.
FUZZ_SECONDS ?= 60
FUZZ_RUNS    ?=
FUZZ_DIR     := $(B)/fuzz
FUZZ_CC      ?= clang
FUZZ_FLAGS   := -g -O1 -fsanitize=fuzzer,address,undefined -fno-sanitize-recover=undefined \
		-I. -D_GNU_SOURCE -std=gnu11
FUZZ_TARGETS :=

# Every module's fragments: DIR/module.mk first, then any other DIR/*.mk
# (a fragment of its own for a part of a module, e.g. drivers/fuzz.mk).
include $(wildcard */module.mk)
include $(filter-out $(wildcard */module.mk),$(wildcard */*.mk))

all: $(BINS)

fuzz: $(foreach t,$(FUZZ_TARGETS),$(FUZZ_DIR)/fuzz_$(t) $(FUZZ_DIR)/seeds_$(t)/.made)
	@for t in $(FUZZ_TARGETS); do \
	  mkdir -p $(FUZZ_DIR)/corpus_$$t; \
	  limit="-max_total_time=$(FUZZ_SECONDS)"; [ -z "$(FUZZ_RUNS)" ] || limit="-runs=$(FUZZ_RUNS)"; \
	  echo "== fuzz_$$t ($$limit)"; \
	  $(FUZZ_DIR)/fuzz_$$t $$limit -print_final_stats=1 \
	    -artifact_prefix=$(FUZZ_DIR)/crash-$$t- $(FUZZ_DIR)/corpus_$$t $(FUZZ_DIR)/seeds_$$t \
	    2>$(FUZZ_DIR)/fuzz_$$t.log || { tail -n 30 $(FUZZ_DIR)/fuzz_$$t.log; exit 1; }; \
	  grep -E '^stat::(number_of_executed_units|peak_rss_mb)|^Done' $(FUZZ_DIR)/fuzz_$$t.log; \
	done

deps:
	bash tools/deps.sh

# Check's per-test timeouts are for the plain build: under the sanitizers the
# same work runs several times slower, so they are stretched (CK_TIMEOUT_MULTIPLIER).
# Line tables only (-g1): the sanitizers' reports keep file and line, and the
# template-heavy C++ compiles a quarter faster (CI's time budget).
asan:
	CK_TIMEOUT_MULTIPLIER=$${CK_TIMEOUT_MULTIPLIER:-4} $(MAKE) B=build/asan SAN=1 OPT=-O1 \
	  DEBUG="-g1 -gz" test

format:
	clang-format -i $(shell git ls-files '*.c' '*.h' '*.cc' '*.hh')

check-format:
	clang-format --dry-run -Werror $(shell git ls-files '*.c' '*.h' '*.cc' '*.hh')

clean:
	rm -rf $(B)

-include $(shell find $(B)/obj -name '*.d' 2>/dev/null)

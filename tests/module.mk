# tests/: one Check suite per module (tests/test_*.c or .cc, one binary each),
# end-to-end scripts (tests/e2e/*.sh) and benchmarks (tests/bench/bench_*.c[c]).
# Support code shared by several tests lives in tests/support/ (linked into
# every test and benchmark binary).
TEST_SRCS    := $(wildcard tests/test_*.c tests/test_*.cc)
TEST_BINS    := $(patsubst tests/%,$(B)/tests/%,$(basename $(TEST_SRCS)))
SUPPORT_SRCS := $(wildcard tests/support/*.c tests/support/*.cc)
SUPPORT_OBJS := $(call objs,$(SUPPORT_SRCS))
BENCH_SRCS   := $(wildcard tests/bench/bench_*.c tests/bench/bench_*.cc)
BENCH_BINS   := $(patsubst tests/bench/%,$(B)/bench/%,$(basename $(BENCH_SRCS)))

$(B)/tests/%: $(B)/obj/tests/%.o $(SUPPORT_OBJS) $(ALL_LIBS)
	@mkdir -p $(@D)
	$(CXX) $(LDFLAGS) -o $@.$$$$.tmp $< $(SUPPORT_OBJS) $(LINK_LIBS) $(EXT_LIBS) $(CHECK_LIBS) && mv -f $@.$$$$.tmp $@

$(B)/bench/%: $(B)/obj/tests/bench/%.o $(SUPPORT_OBJS) $(ALL_LIBS)
	@mkdir -p $(@D)
	$(CXX) $(LDFLAGS) -o $@.$$$$.tmp $< $(SUPPORT_OBJS) $(LINK_LIBS) $(EXT_LIBS) && mv -f $@.$$$$.tmp $@

.PRECIOUS: $(B)/obj/tests/%.o $(B)/obj/tests/bench/%.o

# bench_sfm compares its cached sessions' simulator with today's; test_sim
# checks that truth.json carries it
$(B)/obj/tests/bench/bench_sfm.o $(B)/obj/tests/bench/bench_check.o \
$(B)/obj/tests/bench/bench_sigma.o $(B)/obj/tests/test_sim.o: $(SIM_FINGERPRINT)

# TESTS=pattern restricts the run to matching suites (e.g. make test TESTS=solver).
test: all $(TEST_BINS)
	B=$(B) bash tests/run.sh $(TESTS)

bench: all $(BENCH_BINS)
	B=$(B) bash tests/bench/run.sh $(BENCHES)

# The benches built but not run (CI: a bench that no longer compiles is caught
# at once, not at the next `make bench`).
benches: $(BENCH_BINS)

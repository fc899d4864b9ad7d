# solver/: the C++ solver library (hand-eye methods, selection, time offset,
# SfM in solver/sfm/) and the session simulator (solver/sim/, its own library:
# the solver proper knows nothing of sessions or devices).
SOLVER_SRCS := $(wildcard solver/*.cc solver/sfm/*.cc)
SIM_SRCS    := $(wildcard solver/sim/*.cc solver/sim/*.c)

$(LIB_SOLVER): $(call objs,$(SOLVER_SRCS))
	$(archive)

$(LIB_SIM): $(call objs,$(SIM_SRCS))
	$(archive)

# The simulator's fingerprint: a hash of its sources, written into each
# session's truth.json (generator_fingerprint) so that bench_sfm remakes a
# cached session that an older simulator wrote.
SIM_FINGERPRINT := $(B)/gen/sim_fingerprint.h
$(SIM_FINGERPRINT): $(sort $(SIM_SRCS) $(wildcard solver/sim/*.hh solver/sim/*.h))
	@mkdir -p $(@D)
	printf '#define HE_SIM_FINGERPRINT "%s"\n' \
		"$$(cat $^ | sha256sum | cut -c1-16)" > $@.$$$$.tmp && mv -f $@.$$$$.tmp $@
$(call objs,solver/sim/session_json.cc): $(SIM_FINGERPRINT)

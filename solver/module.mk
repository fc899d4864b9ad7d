# solver/: the C++ solver library (hand-eye methods, selection, time offset,
# SfM in solver/sfm/) and the session simulator (solver/sim/, its own library:
# the solver proper knows nothing of sessions or devices).
SOLVER_SRCS := $(wildcard solver/*.cc solver/sfm/*.cc)
SIM_SRCS    := $(wildcard solver/sim/*.cc solver/sim/*.c)

$(LIB_SOLVER): $(call objs,$(SOLVER_SRCS))
	$(archive)

$(LIB_SIM): $(call objs,$(SIM_SRCS))
	$(archive)

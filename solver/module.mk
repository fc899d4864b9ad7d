# solver/: the C++ solver library (hand-eye methods, selection, time offset,
# SfM in solver/sfm/). It knows no device and no session: nothing here
# includes drivers/ or sim/ (checked by tests/check_layout.sh in make test).
SOLVER_SRCS := $(wildcard solver/*.cc solver/sfm/*.cc)

$(LIB_SOLVER): $(call objs,$(SOLVER_SRCS))
	$(archive)

# report/: the calibration report (libhereport): one self-contained HTML page
# with inline SVG figures, written by `handeye calibrate|solve --report DIR`
# and by handeyed. C API in report/report.h; it uses the solver's C API
# (handeye.h), so it comes before the solver in ALL_LIBS.
LIB_REPORT  := $(B)/lib/libhereport.a
REPORT_SRCS := $(wildcard report/*.cc)

$(LIB_REPORT): $(call objs,$(REPORT_SRCS))
	$(archive)

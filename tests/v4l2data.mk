# tests/v4l2data.mk: `make v4l2-data` rebuilds the synthetic V4L2 recordings
# tests/data/v4l2_*.rec and their golden outputs (.chk) with their generator
# tests/data/v4l2_gen.c (not part of `make all`; the outputs are committed).
$(B)/bin/v4l2_gen: tests/data/v4l2_gen.c $(LIB_DRIVERS)
	@mkdir -p $(@D)
	$(CC) $(CPPFLAGS) -std=gnu11 $(OPT) $(WARN) -o $@ $< $(LIB_DRIVERS) $(EXT_LIBS)

.PHONY: v4l2-data
v4l2-data: $(B)/bin/v4l2_gen
	$(B)/bin/v4l2_gen tests/data

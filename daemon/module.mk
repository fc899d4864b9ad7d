# daemon/: handeyed and handeyectl. Everything but the two mains goes into
# a library so the tests can link it. The LCM types generated from proto/
# are added to the library by proto/module.mk.
DAEMON_MAINS := daemon/handeyed.c daemon/handeyectl.c
DAEMON_SRCS  := $(filter-out $(DAEMON_MAINS),$(wildcard daemon/*.c))
BINS         += $(B)/bin/handeyed $(B)/bin/handeyectl

$(LIB_DAEMON): $(call objs,$(DAEMON_SRCS))
	$(archive)

$(B)/obj/daemon/handeyed.o: CPPFLAGS += -DHANDEYED_CONF='"$(PREFIX)/etc/handeyed/handeyed.conf"'

$(B)/bin/handeyed $(B)/bin/handeyectl: $(B)/bin/%: $(B)/obj/daemon/%.o $(ALL_LIBS)
	@mkdir -p $(@D)
	$(CXX) $(LDFLAGS) -o $@.$$$$.tmp $< $(LINK_LIBS) $(EXT_LIBS) && mv -f $@.$$$$.tmp $@

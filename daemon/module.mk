# daemon/: handeyed and handeyectl. Everything but the two mains goes into
# a library so the tests can link it.
DAEMON_MAINS := daemon/handeyed.c daemon/handeyectl.c
DAEMON_SRCS  := $(filter-out $(DAEMON_MAINS),$(wildcard daemon/*.c))

$(LIB_DAEMON): $(call objs,$(DAEMON_SRCS))
	$(archive)

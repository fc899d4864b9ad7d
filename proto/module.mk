# proto/: LCM message sources. Generated C and Java go below $(B)/gen.
#
# lcm-gen writes the C types to $(B)/gen/lcm (compiled into libhedaemon.a) and
# the Java classes to $(B)/gen/java, which javac + jar turn into
# $(B)/share/handeye-lcm.jar so that lcm-spy decodes every channel;
# $(B)/bin/handeye-spy runs lcm.spy.Spy with it (Debian 12's own lcm-spy
# script passes -Xincgc, which OpenJDK 17 refuses). Generation is done in a
# temporary directory and renamed, since several makes share $(B).
LCM_SRCS    := $(wildcard proto/*.lcm)
LCM_TYPES   := $(patsubst proto/%.lcm,handeye_%,$(LCM_SRCS))
LCM_GEN_C   := $(patsubst %,$(B)/gen/lcm/%.c,$(LCM_TYPES))
LCM_GEN_H   := $(patsubst %,$(B)/gen/lcm/%.h,$(LCM_TYPES))
LCM_OBJS    := $(call objs,$(LCM_GEN_C))
LCM_JAR     := $(B)/share/handeye-lcm.jar
LCM_SYS_JAR ?= /usr/share/java/lcm.jar
# lcm.spy's field plots (libjchart2d-java) and what jchart2d needs
JCHART2D_JARS ?= /usr/share/java/jchart2d.jar:/usr/share/java/jide-oss.jar:/usr/share/java/xmlgraphics-commons.jar
BINS        += $(LCM_JAR) $(B)/bin/handeye-spy

$(B)/gen/lcm/.stamp: $(LCM_SRCS) proto/module.mk
	@mkdir -p $(B)/gen
	rm -rf $(B)/gen/lcm.$$$$.tmp && mkdir -p $(B)/gen/lcm.$$$$.tmp && \
	lcm-gen -c --c-cpath $(B)/gen/lcm.$$$$.tmp --c-hpath $(B)/gen/lcm.$$$$.tmp $(LCM_SRCS) && \
	mkdir -p $(B)/gen/lcm && \
	for f in $(B)/gen/lcm.$$$$.tmp/*; do \
		cmp -s $$f $(B)/gen/lcm/$${f##*/} || mv -f $$f $(B)/gen/lcm/; done && \
	rm -rf $(B)/gen/lcm.$$$$.tmp && touch $@

$(LCM_GEN_C) $(LCM_GEN_H): $(B)/gen/lcm/.stamp
	@test -f $@

# The wire layout of each type, for daemon/wire.c's checks before decoding.
LCM_WIRE_H := $(B)/gen/lcm/handeye_wire.h
$(LCM_WIRE_H): $(LCM_SRCS) proto/wire_spec.pl
	@mkdir -p $(@D)
	perl proto/wire_spec.pl $(LCM_SRCS) > $@.$$$$.tmp && mv -f $@.$$$$.tmp $@
LCM_GEN_H += $(LCM_WIRE_H)

# Generated code: no -Werror for lcm-gen's style, but still warnings shown.
$(LCM_OBJS): CFLAGS := $(filter-out -Werror,$(CFLAGS))
$(LCM_OBJS): $(LCM_GEN_H)

# The daemon library carries the generated C types.
$(LIB_DAEMON): $(LCM_OBJS)

# Anything of the daemon (and its tests and benchmark) may include the types.
$(call objs,$(DAEMON_SRCS) $(DAEMON_MAINS)): | $(LCM_GEN_H)
$(B)/obj/tests/test_lcm.o $(B)/obj/tests/test_state.o $(B)/obj/tests/test_persist.o \
	$(B)/obj/tests/test_ring.o $(B)/obj/tests/test_config.o \
	$(B)/obj/tests/test_systemd.o $(B)/obj/tests/test_watchdog.o \
	$(B)/obj/tests/bench/bench_daemon.o: | $(LCM_GEN_H)

$(LCM_JAR): $(LCM_SRCS) proto/module.mk
	@mkdir -p $(@D) $(B)/gen
	rm -rf $(B)/gen/java.$$$$.tmp && mkdir -p $(B)/gen/java.$$$$.tmp/src $(B)/gen/java.$$$$.tmp/classes && \
	lcm-gen -j --jpath $(B)/gen/java.$$$$.tmp/src $(LCM_SRCS) && \
	javac -nowarn -source 8 -target 8 -cp $(LCM_SYS_JAR) -d $(B)/gen/java.$$$$.tmp/classes \
		$$(find $(B)/gen/java.$$$$.tmp/src -name '*.java') 2>&1 | grep -v 'bootstrap class path' ; \
	test -f $(B)/gen/java.$$$$.tmp/classes/handeye/command_t.class && \
	jar cf $@.$$$$.tmp -C $(B)/gen/java.$$$$.tmp/classes . && mv -f $@.$$$$.tmp $@ && \
	rm -rf $(B)/gen/java.$$$$.tmp

# The launcher: LCM's spy with our types on the class path. HANDEYE_LCM_JAR
# overrides where the jar is looked for (make install writes the installed path).
# $(call spy_sed,JAR): the sed that makes the launcher for the types' jar at JAR.
spy_sed = sed -e 's|@LCM_SYS_JAR@|$(LCM_SYS_JAR)|g' -e 's|@JCHART2D_JARS@|$(JCHART2D_JARS)|g' \
	-e 's|@HANDEYE_JAR@|$(1)|g'
$(B)/bin/handeye-spy: proto/handeye-spy.in proto/module.mk
	@mkdir -p $(@D)
	$(call spy_sed,$(abspath $(LCM_JAR))) $< > $@.tmp && \
	chmod 755 $@.tmp && mv -f $@.tmp $@

# tools/handeye/: the offline tool. Each tools/handeye/cmd_*.c[c] defines its
# subcommands with HANDEYE_COMMAND(name, "help") { ... }; the table main.c
# dispatches on is generated from those lines, so a new command needs no edit
# elsewhere.
HANDEYE_SRCS := $(wildcard tools/handeye/*.c tools/handeye/*.cc)
HANDEYE_CMDS := $(B)/gen/handeye_commands.h
BINS += $(B)/bin/handeye

$(HANDEYE_CMDS): $(filter tools/handeye/cmd_%,$(HANDEYE_SRCS)) tools/module.mk
	@mkdir -p $(@D)
	grep -h '^HANDEYE_COMMAND(' $(filter tools/handeye/cmd_%,$(HANDEYE_SRCS)) /dev/null \
	  | sed -e 's/^HANDEYE_COMMAND(\([a-z_0-9]*\), *\(".*"\)).*/X(\1, \2)/' | sort > $@.tmp
	cmp -s $@.tmp $@ || mv $@.tmp $@; rm -f $@.tmp

$(B)/obj/tools/handeye/main.o: $(HANDEYE_CMDS)

$(B)/bin/handeye: $(call objs,$(HANDEYE_SRCS)) $(ALL_LIBS)
	@mkdir -p $(@D)
	$(CXX) $(LDFLAGS) -o $@.$$$$.tmp $(call objs,$(HANDEYE_SRCS)) $(LINK_LIBS) $(EXT_LIBS) && mv -f $@.$$$$.tmp $@

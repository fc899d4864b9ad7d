# daemon/fuzz.mk: libFuzzer targets of the three LCM types as handeyed and
# handeyectl decode them (daemon/wire.c, then lcm-gen's decoder), seeded with
# a valid message of each and the forged commands of the hostile-input issue
# (daemon/fuzz/fuzz_lcm_seeds.c). Run with the others by `make fuzz`.
FUZZ_LCM_TYPES := command result status
FUZZ_TARGETS   += $(addprefix lcm_,$(FUZZ_LCM_TYPES))
FUZZ_LCM_SRCS  := daemon/fuzz/fuzz_lcm.c daemon/wire.c $(LCM_GEN_C)

$(FUZZ_DIR)/fuzz_lcm_%: $(FUZZ_LCM_SRCS) daemon/wire.h $(LCM_GEN_H)
	@mkdir -p $(@D)
	$(FUZZ_CC) $(FUZZ_FLAGS) -I$(B)/gen/lcm -DFUZZ_TYPE=$*_t \
		-DFUZZ_$(shell echo $* | tr a-z A-Z) -o $@ $(filter %.c,$^) -llcm

$(FUZZ_DIR)/fuzz_lcm_seeds: daemon/fuzz/fuzz_lcm_seeds.c $(LCM_GEN_C) $(LCM_GEN_H)
	@mkdir -p $(@D)
	$(FUZZ_CC) -g -O1 -I. -I$(B)/gen/lcm -o $@ $(filter %.c,$^) -llcm

$(FUZZ_DIR)/seeds_lcm_%/.made: $(FUZZ_DIR)/fuzz_lcm_seeds
	rm -rf $(FUZZ_DIR)/seeds_lcm.tmp && mkdir -p $(FUZZ_DIR)/seeds_lcm.tmp && \
	$(FUZZ_DIR)/fuzz_lcm_seeds $(FUZZ_DIR)/seeds_lcm.tmp && \
	rm -rf $(@D) && mv $(FUZZ_DIR)/seeds_lcm.tmp/$*_t $(@D) && rm -rf $(FUZZ_DIR)/seeds_lcm.tmp && \
	touch $@

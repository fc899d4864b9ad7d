# sim/: the session simulator (libhesim): hand-held motion, pose streams with
# the noise models, the rendered endoscope images, and session files on disk
# (DTrack datagrams in a pcap, TUM poses, truth.json). It may use solver/
# (geometry, methods) and drivers/ (the DTrack formatter, the pcap writer);
# neither of those uses it.
SIM_SRCS := $(wildcard sim/*.cc sim/*.c)

$(LIB_SIM): $(call objs,$(SIM_SRCS))
	$(archive)

# The simulator's fingerprint: a hash of its sources, written into each
# session's truth.json (generator_fingerprint) so that bench_sfm remakes a
# cached session that an older simulator wrote.
SIM_FINGERPRINT := $(B)/gen/sim_fingerprint.h
$(SIM_FINGERPRINT): $(sort $(SIM_SRCS) $(wildcard sim/*.hh sim/*.h))
	@mkdir -p $(@D)
	printf '#define HE_SIM_FINGERPRINT "%s"\n' \
		"$$(cat $^ | sha256sum | cut -c1-16)" > $@.$$$$.tmp && mv -f $@.$$$$.tmp $@
$(call objs,sim/session_json.cc): $(SIM_FINGERPRINT)

# drivers/fuzz.mk: the libFuzzer targets of the two tracker parsers (`make
# fuzz`, in the top-level Makefile, runs every target of FUZZ_TARGETS), each
# seeded with a corpus made of the test data.

$(FUZZ_DIR)/fuzz_dtrack: drivers/fuzz/fuzz_dtrack.c drivers/dtrack.c drivers/dtrack.h
	@mkdir -p $(@D)
	$(FUZZ_CC) $(FUZZ_FLAGS) -o $@ $(filter %.c,$^) -lm

$(FUZZ_DIR)/fuzz_ndi: drivers/fuzz/fuzz_ndi.c drivers/ndi.c drivers/ndi.h
	@mkdir -p $(@D)
	$(FUZZ_CC) $(FUZZ_FLAGS) -o $@ $(filter %.c,$^) -lm

# Seeds: the manual's 6d example and a full frame; every reply of the NDI session.
$(FUZZ_DIR)/seeds_dtrack/.made: tests/data/dtrack_session.tum
	@mkdir -p $(@D)
	printf 'fr 21753\r\nts 39596.024831\r\n6dcal 2\r\n6d 1 [0 1.000][326.848 -187.216 109.503 -160.4704 -3.6963 -7.0913][-0.940508 -0.339238 -0.019025 0.333599 -0.932599 0.137735 -0.064467 0.123194 0.990286]\r\n3d 1 [1 1.000][1 2 3]\r\n' > $(@D)/manual
	printf 'fr 1\r\nts2 1765497596 24831 1500\r\n6di 1 [1 2 0.125][4 5 6][1 0 0 0 1 0 0 0 1]\r\ngl 0\r\n' > $(@D)/inertial
	touch $@

$(FUZZ_DIR)/seeds_ndi/.made: tests/data/ndi_session.txt tests/data/ndi_bx.txt
	@mkdir -p $(@D)
	awk '$$2 == "<" { s = $$3; gsub(/\\n/, "\n", s); n++; \
	       f = sprintf("$(@D)/c%03d", n); printf "\000%s", s > f; close(f); \
	       f = sprintf("$(@D)/t%03d", n); printf "\001%s", substr(s, 1, length(s) - 4) > f; close(f) } \
	     $$2 == ">" { n++; f = sprintf("$(@D)/r%03d", n); printf "\004%s %s %s", $$1, $$2, $$3 > f; close(f) }' $<
	/usr/bin/python3 -c 'import sys; \
	  rows = [l.rstrip("\n").split(" ", 2) for l in open(sys.argv[1]) if not l.startswith("#")]; \
	  bx = [r[2].encode().decode("unicode_escape").encode("latin-1") for r in rows if r[1] == "<"]; \
	  [open("%s/b%03d" % (sys.argv[2], i), "wb").write(b"\x05" + b) for i, b in enumerate(bx) if b[:1] == b"\xc4"]' \
	  tests/data/ndi_bx.txt $(@D)
	touch $@

FUZZ_TARGETS += dtrack ndi

# daemon/demo.mk: `make demo`, the README's first command. Builds what is
# missing, simulates a session (build/demo/session, made once), starts
# handeyed on it (camera replay, tracker over UDP from `handeye replay`, LCM
# on loopback), triggers "calibrate now" with handeyectl and prints the
# published result beside the truth.
.PHONY: demo
demo: all
	B=$(B) bash tests/e2e/demo.bash

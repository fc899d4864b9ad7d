# tests/bench/peers.mk: `make bench-peers` runs COLMAP 3.8 (if installed; it is
# optional and not in tools/deps.sh) on the sessions of bench_sfm and prints
# its accuracy and time next to ours (tests/bench/peers_colmap.sh).
bench-peers: $(B)/bin/handeye $(B)/bench/bench_sfm
	B=$(B) $(B)/bench/bench_sfm --sessions-only
	B=$(B) bash tests/bench/peers_colmap.sh $(PEER_SESSIONS)

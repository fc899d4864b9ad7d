# tests/sfm_peers.mk: pulls in tests/bench/peers.mk (`make bench-peers`), which
# the top-level Makefile's one-level */*.mk wildcard does not reach.
include tests/bench/peers.mk

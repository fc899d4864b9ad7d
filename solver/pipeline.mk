# solver/pipeline.mk: the solve pipeline's fragment (solver-pipeline engineer).
# api.cc calls the relative-movement methods (solver/methods.cc) and
# joint_refine (solver/joint.cc) only while their sources are in the tree:
# they are written concurrently, and a call into an object that does not
# exist yet would break every link. api.o is rebuilt when they appear.
HE_PIPE_PEERS := $(wildcard solver/methods.cc solver/joint.cc)
$(B)/obj/solver/api.o: $(HE_PIPE_PEERS)
$(B)/obj/solver/api.o: CPPFLAGS += $(if $(wildcard solver/methods.cc),-DHE_HAVE_METHODS=1) \
	$(if $(wildcard solver/joint.cc),-DHE_HAVE_JOINT=1)

# drivers/: device drivers (ops tables) and their recorded-stream fakes, plus
# the C shim over OpenCV for image decoding. C code only reaches OpenCV here.
DRIVERS_SRCS := $(wildcard drivers/*.c drivers/*.cc)

$(LIB_DRIVERS): $(call objs,$(DRIVERS_SRCS))
	$(archive)

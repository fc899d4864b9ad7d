# drivers/imgconv.mk: drivers/imgconv.cc decodes MJPEG through libjpeg-turbo's
# libjpeg API (libjpeg62-turbo), whose memory manager it replaces by arenas so
# that decoding allocates nothing per frame; turbojpeg is kept for encoding.
EXT_LIBS += -ljpeg

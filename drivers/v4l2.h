/*
 * v4l2.h: the V4L2 camera backend's own entry point, for callers that bring
 * their own syscall seam (tests: the fake device of v4l2_fake.h). cam_open()
 * with "v4l2:PATH" is this with v4l2_sys_libc; "v4l2-fake:RECORDING" is this
 * over a fake device that the cam owns.
 */
#ifndef HE_V4L2_H
#define HE_V4L2_H

#include "drivers/camera.h"
#include "drivers/v4l2_sys.h"

#ifdef __cplusplus
extern "C" {
#endif

/*
 * Opens the V4L2 device at path through sys (which must outlive the cam),
 * negotiates a format per cfg (NULL: defaults), maps the buffers and starts
 * streaming. Returns 0 and *ret, or a negative errno (see cam_open()).
 */
int cam_v4l2_open_sys(const char *path, const struct cam_config *cfg, const struct v4l2_sys *sys,
                      struct cam **ret);

#ifdef __cplusplus
}
#endif

#endif

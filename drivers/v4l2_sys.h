/*
 * v4l2_sys.h: the syscall seam under the V4L2 driver. The driver makes every
 * device call through a struct v4l2_sys; v4l2_sys_libc is the real one
 * (libc's open/close/ioctl/mmap/munmap/poll), and the fake V4L2 device
 * (v4l2_fake.h) provides one that emulates the kernel's V4L2 protocol.
 *
 * Each function behaves like its libc namesake: -1 (MAP_FAILED for mmap)
 * with errno set on failure. ctx is passed back unchanged.
 */
#ifndef HE_V4L2_SYS_H
#define HE_V4L2_SYS_H

#include <poll.h>
#include <stddef.h>
#include <sys/types.h>

#ifdef __cplusplus
extern "C" {
#endif

struct v4l2_sys {
	int (*open)(void *ctx, const char *path, int flags);           /* open(2) */
	int (*close)(void *ctx, int fd);                               /* close(2) */
	int (*ioctl)(void *ctx, int fd, unsigned long req, void *arg); /* ioctl(2) */
	void *(*mmap)(void *ctx, size_t len, int prot, int flags, int fd,
	              off_t off);                         /* mmap(2), addr NULL */
	int (*munmap)(void *ctx, void *addr, size_t len); /* munmap(2) */
	int (*poll)(void *ctx, struct pollfd *fds, nfds_t n, int timeout_ms); /* poll(2) */
	void *ctx; /* the backend's state */
};

/* The real system calls. */
extern const struct v4l2_sys v4l2_sys_libc;

/* ioctl(2) retried on EINTR, through sys. */
int v4l2_xioctl(const struct v4l2_sys *sys, int fd, unsigned long req, void *arg);

#ifdef __cplusplus
}
#endif

#endif

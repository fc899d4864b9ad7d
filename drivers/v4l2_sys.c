/*
 * v4l2_sys.c: the real syscall seam of the V4L2 driver (libc).
 */
#include "drivers/v4l2_sys.h"

#include <errno.h>
#include <fcntl.h>
#include <sys/ioctl.h>
#include <sys/mman.h>
#include <unistd.h>

static int libc_open(void *ctx, const char *path, int flags)
{
	return open(path, flags | O_CLOEXEC);
}

static int libc_close(void *ctx, int fd)
{
	return close(fd);
}

static int libc_ioctl(void *ctx, int fd, unsigned long req, void *arg)
{
	return ioctl(fd, req, arg);
}

static void *libc_mmap(void *ctx, size_t len, int prot, int flags, int fd, off_t off)
{
	return mmap(NULL, len, prot, flags, fd, off);
}

static int libc_munmap(void *ctx, void *addr, size_t len)
{
	return munmap(addr, len);
}

static int libc_poll(void *ctx, struct pollfd *fds, nfds_t n, int timeout_ms)
{
	return poll(fds, n, timeout_ms);
}

const struct v4l2_sys v4l2_sys_libc = {
    .open = libc_open,
    .close = libc_close,
    .ioctl = libc_ioctl,
    .mmap = libc_mmap,
    .munmap = libc_munmap,
    .poll = libc_poll,
    .ctx = NULL,
};

int v4l2_xioctl(const struct v4l2_sys *sys, int fd, unsigned long req, void *arg)
{
	int rc;
	do {
		rc = sys->ioctl(sys->ctx, fd, req, arg);
	} while (rc < 0 && errno == EINTR);
	return rc;
}

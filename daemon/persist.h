/*
 * persist.h: the current valid calibration in the state directory.
 *
 * File STATE_DIR/calibration.state, a text file of "key = value" lines in
 * an INI section [calibration] (read back with libinih), ending with a line
 * "crc32 = XXXXXXXX" over every byte before it. Written atomically: a
 * temporary file in the same directory is written and fsync()ed, renamed
 * over the old file, and the directory is fsync()ed; so after a crash at any
 * point the file is the old or the new one, never a mixture. A file whose
 * CRC does not match or that does not parse is an error naming the file and
 * line, and the daemon starts without a calibration.
 *
 * Conventions: 0 or a negative errno; ret_* untouched on failure.
 */
#ifndef HE_DAEMON_PERSIST_H
#define HE_DAEMON_PERSIST_H

#include <stddef.h>

#include "daemon/state.h"

#ifdef __cplusplus
extern "C" {
#endif

#define PERSIST_FILE "calibration.state"
#define PERSIST_TMP "calibration.state.tmp"

/* Writes c to dir/calibration.state atomically (see above). err gets why. */
int persist_save(const char *dir, const struct st_calib *c, char *err, size_t errlen);

/*
 * Reads dir/calibration.state into *ret. -ENOENT if there is none, -EBADMSG
 * if it is corrupt (err: "PATH:LINE: what"), other -errno if unreadable.
 * A stale temporary file from an interrupted save is removed.
 */
int persist_load(const char *dir, struct st_calib *ret, char *err, size_t errlen);

/* Removes dir/calibration.state (RESET); a missing file is fine. */
int persist_remove(const char *dir, char *err, size_t errlen);

/* Formats c as the file's text (without the crc line); returns length or -ENOSPC. */
int persist_format(const struct st_calib *c, char *buf, size_t len);

/* CRC-32 (IEEE 802.3, reflected, as zlib's crc32()) of len bytes. */
unsigned long persist_crc32(const void *data, size_t len);

#ifdef __cplusplus
}
#endif

#endif

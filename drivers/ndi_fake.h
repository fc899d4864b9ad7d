/*
 * ndi_fake.h: a fake NDI Combined API device on a pseudo-terminal that
 * answers from a serial recording (ndi.h's tracker.ndi format), gpsfake
 * style. It is the recorded-stream backend of the NDI driver ("ndireplay:"
 * in tracker.h) and the device of tests/test_ndi.c.
 *
 * The fake waits for each recorded '>' command, answers with the '<' lines
 * that follow it (after the recorded delay when paced), treats '! break' as
 * the host's serial break and performs '! unplug' (closes the pty and opens a
 * new one under the same symlink, as a USB serial adapter re-enumerates). A
 * pty cannot carry a break condition, so the host's tcflush() right before
 * tcsendbreak() (reported to the master in TIOCPKT packet mode) stands for
 * it. After the last entry the device goes quiet. Prefix ndi_fake_.
 */
#ifndef HE_NDI_FAKE_H
#define HE_NDI_FAKE_H

#ifdef __cplusplus
extern "C" {
#endif

struct ndi_fake;

struct ndi_fake_stats {
	int entries;    /* entries in the script */
	int position;   /* entries played so far */
	int mismatches; /* host commands that differed from the script (answered ERROR01) */
	int breaks;     /* breaks seen */
	int unplugs;    /* unplugs performed */
	int done;       /* the script has been played to its end */
};

/*
 * Loads script_path, creates the pty with link_path pointing at its slave,
 * and starts the device thread. paced: wait the recorded time between a
 * command and each reply. Returns 0 and *ret, -ENOENT/-EBADMSG for the
 * script, or the errno of the pty calls.
 */
int ndi_fake_open(const char *script_path, const char *link_path, int paced, struct ndi_fake **ret);

/* Copies the counters (thread-safe snapshot). */
void ndi_fake_stats(struct ndi_fake *f, struct ndi_fake_stats *ret);

/* Stops the thread, closes the pty, removes the link (NULL is fine). */
void ndi_fake_close(struct ndi_fake *f);

#ifdef __cplusplus
}
#endif

#endif

// logging.cc: glog, as the libraries under the solver use it (Ceres), set up
// once by each program (he_init_logging: handeye and handeyed call it first).
//
// Without InitGoogleLogging glog prints "WARNING: Logging before
// InitGoogleLogging() is written to STDERR" and then every Ceres warning
// ("Linear solver failure", a Cholesky that failed on a degenerate problem)
// on the user's terminal or into the daemon's journal. The solver reports
// such failures itself, as a status and a reason, so glog is initialised with
// nothing below FATAL logged (and no log files written); HANDEYE_GLOG=1 keeps
// glog's own defaults (to stderr) for debugging.
#include <cstdlib>
#include <cstring>
#include <glog/logging.h>

#include "handeye.h"

extern "C" void he_init_logging(const char *argv0)
{
	const char *keep = getenv("HANDEYE_GLOG");
	FLAGS_logtostderr = true; // never a file under /tmp
	if (keep == nullptr || strcmp(keep, "1") != 0) {
		FLAGS_minloglevel = google::GLOG_FATAL;
		FLAGS_stderrthreshold = google::GLOG_FATAL;
	}
	google::InitGoogleLogging(argv0 ? argv0 : "handeye");
}

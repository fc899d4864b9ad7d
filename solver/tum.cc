// tum.cc: TUM trajectory files, pose interpolation and pose helpers of the
// solve pipeline (he_tum_read, he_tum_write, he_interp_pose).
#include <cerrno>
#include <cmath>
#include <cstdarg>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <exception>
#include <new>
#include <string>
#include <unistd.h>

#include "pipeline.hh"

namespace
{

// A file quaternion whose norm is further than this from 1 is an error ("far
// from unit norm"); closer ones are normalised. Files print 6-17 digits, so
// honest rounding stays below 1e-5.
const double TUM_QUAT_NORM_TOL = 1e-3;
// Fields of a TUM line: timestamp tx ty tz qx qy qz qw.
const int TUM_FIELDS = 8;
const size_t TUM_INITIAL_CAP = 1024;
// Bounds of a trajectory file (docs/offline-tool-bounds.md). A pose line
// needs < 200 bytes; a line past TUM_MAX_LINE (a binary file, /dev/zero, a
// runaway comment) is refused as soon as that many bytes are read.
const size_t TUM_MAX_LINE = 1u << 20;     // bytes a line, newline included
const size_t TUM_MAX_BYTES = 1u << 29;    // 512 MiB a file (4 Mi poses take ~300 MiB)
const size_t TUM_MAX_POSES = 1u << 22;    // 4,194,304 poses: 70 min at 1 kHz
const size_t TUM_MAX_COMMENTS = 1u << 20; // comment and blank lines
const size_t TUM_MAX_DROPPED = 1u << 22;  // lines dropped in all
const size_t TUM_MAX_DROP_RUN = 1u << 16; // consecutive lines whose time does not increase
// |timestamp| bound: 2^33 s (272 years) keeps a double's resolution at 2 us,
// so that 1 kHz stamps stay distinct; nanoseconds since the epoch (1.7e18)
// or 1e308 are refused rather than swallowing the lines after them.
const double TUM_MAX_ABS_T = 8589934592.0;
// A timestamp further than this behind the last pose kept is a clock jump
// (or two files concatenated), not a repeated line: an error naming both
// lines, instead of dropping everything until the clock catches up.
const double TUM_MAX_BACKSTEP_S = 1.0;

void set_err(char *err, size_t errlen, const char *fmt, ...)
{
	if (!err || errlen == 0) {
		return;
	}
	va_list ap;
	va_start(ap, fmt);
	vsnprintf(err, errlen, fmt, ap);
	va_end(ap);
}

// Parses one non-comment line into 8 numbers. Returns "" or what is wrong.
const char *parse_line(char *line, double v[TUM_FIELDS])
{
	char *p = line;
	int n = 0;
	for (;;) {
		while (*p == ' ' || *p == '\t' || *p == ',') {
			p++;
		}
		if (*p == '\0' || *p == '\n' || *p == '\r' || *p == '#') {
			break;
		}
		if (n == TUM_FIELDS) {
			return "more than 8 fields";
		}
		char *end = nullptr;
		errno = 0;
		v[n] = strtod(p, &end);
		if (end == p || (*end && !strchr(" \t,\r\n#", *end))) {
			return "not a number";
		}
		if (errno == ERANGE || !std::isfinite(v[n])) {
			return "value out of range or not finite";
		}
		n++;
		p = end;
	}
	if (n != TUM_FIELDS) {
		return "expected 8 fields 'timestamp tx ty tz qx qy qz qw'";
	}
	return "";
}

// True if the line holds nothing but blanks or a comment.
bool blank_line(const char *line)
{
	for (const char *p = line; *p; p++) {
		if (*p == '#') {
			return true;
		}
		if (!strchr(" \t\r\n", *p)) {
			return false;
		}
	}
	return true;
}

// Appends a pose, growing the array. -ENOMEM on failure.
int push_pose(he_pose **arr, size_t *n, size_t *cap, const he_pose &p)
{
	if (*n == *cap) {
		size_t nc = *cap ? *cap * 2 : TUM_INITIAL_CAP;
		void *q = realloc(*arr, nc * sizeof(he_pose));
		if (!q) {
			return -ENOMEM;
		}
		*arr = static_cast<he_pose *>(q);
		*cap = nc;
	}
	(*arr)[(*n)++] = p;
	return 0;
}

// Turns 8 parsed values into a pose (normalised). Returns "" or the error.
const char *make_pose(const double v[TUM_FIELDS], he_pose *p)
{
	double norm = std::sqrt(v[4] * v[4] + v[5] * v[5] + v[6] * v[6] + v[7] * v[7]);
	if (std::fabs(norm - 1) > TUM_QUAT_NORM_TOL) {
		return "quaternion far from unit norm";
	}
	p->t = v[0];
	for (int k = 0; k < 3; k++) {
		p->p[k] = v[1 + k];
	}
	p->q[0] = v[7] / norm;
	p->q[1] = v[4] / norm;
	p->q[2] = v[5] / norm;
	p->q[3] = v[6] / norm;
	return "";
}

} // namespace

namespace he
{

Eigen::Quaterniond pose_quat(const he_pose &p)
{
	return Eigen::Quaterniond(p.q[0], p.q[1], p.q[2], p.q[3]);
}

Rigid pose_rigid(const he_pose &p)
{
	Rigid r;
	r.R = pose_quat(p).normalized().toRotationMatrix();
	r.t = Eigen::Vector3d(p.p[0], p.p[1], p.p[2]);
	return r;
}

void result_set_transform(he_result *r, const Rigid &X)
{
	for (int i = 0; i < 3; i++) {
		for (int j = 0; j < 3; j++) {
			r->T_marker_camera[i][j] = X.R(i, j);
		}
		r->T_marker_camera[i][3] = X.t(i);
		r->T_marker_camera[3][i] = 0;
		r->t_marker_camera_m[i] = X.t(i);
	}
	r->T_marker_camera[3][3] = 1;
	Eigen::Quaterniond q(X.R);
	q.normalize();
	double sg = q.w() < 0 ? -1 : 1;
	r->q_marker_camera[0] = sg * q.w();
	r->q_marker_camera[1] = sg * q.x();
	r->q_marker_camera[2] = sg * q.y();
	r->q_marker_camera[3] = sg * q.z();
}

std::string check_stream(const he_pose *poses, size_t n, const char *what, double tol)
{
	char buf[160];
	for (size_t i = 0; i < n; i++) {
		const he_pose &p = poses[i];
		bool finite = std::isfinite(p.t);
		for (int k = 0; k < 3; k++) {
			finite = finite && std::isfinite(p.p[k]);
		}
		for (int k = 0; k < 4; k++) {
			finite = finite && std::isfinite(p.q[k]);
		}
		if (!finite) {
			snprintf(buf, sizeof(buf), "%s pose %zu: value not finite", what, i);
			return buf;
		}
		if (i > 0 && !(p.t > poses[i - 1].t)) {
			snprintf(buf, sizeof(buf), "%s pose %zu: timestamp does not increase", what,
			         i);
			return buf;
		}
		double norm = std::sqrt(p.q[0] * p.q[0] + p.q[1] * p.q[1] + p.q[2] * p.q[2] +
		                        p.q[3] * p.q[3]);
		if (std::fabs(norm - 1) > tol) {
			snprintf(buf, sizeof(buf), "%s pose %zu: quaternion norm %.9g is not 1",
			         what, i, norm);
			return buf;
		}
	}
	return "";
}

} // namespace he

namespace
{

// Reads one line (newline kept) into buf, at most TUM_MAX_LINE bytes:
// 1, 0 at the end of the file, -E2BIG for a longer line, -EILSEQ for a NUL
// byte (not a text file), -EIO for a read error. *total counts the bytes.
int read_line(FILE *f, std::string *buf, size_t *total)
{
	buf->clear();
	for (;;) {
		int c = getc_unlocked(f);
		if (c == EOF) {
			return ferror(f) ? -EIO : buf->empty() ? 0 : 1;
		}
		if (c == '\0') {
			return -EILSEQ;
		}
		if (buf->size() >= TUM_MAX_LINE || ++*total > TUM_MAX_BYTES) {
			return -E2BIG;
		}
		buf->push_back((char)c);
		if (c == '\n') {
			return 1;
		}
	}
}

} // namespace

// Reads the lines of an open file (see he_tum_read). Returns 0 or -errno.
static int tum_read_stream(FILE *f, const char *path, he_pose **arr, size_t *n, size_t *dropped,
                           char *err, size_t errlen)
{
	std::string line;
	line.reserve(256);
	size_t cap = 0, total = 0, lineno = 0, run = 0, last_line = 0, comments = 0;
	int rc;
	while ((rc = read_line(f, &line, &total)) > 0) {
		lineno++;
		if (blank_line(line.c_str())) {
			if (++comments > TUM_MAX_COMMENTS) {
				set_err(err, errlen, "%s:%zu: more than %zu comment or blank lines",
				        path, lineno, TUM_MAX_COMMENTS);
				return -EFBIG;
			}
			continue;
		}
		double v[TUM_FIELDS];
		he_pose p;
		const char *why = parse_line(&line[0], v);
		if (!*why && std::fabs(v[0]) > TUM_MAX_ABS_T) {
			why = "timestamp beyond +-2^33 s (seconds expected)";
		}
		if (!*why) {
			why = make_pose(v, &p);
		}
		if (*why) {
			set_err(err, errlen, "%s:%zu: %s", path, lineno, why);
			return -EINVAL;
		}
		if (*n > 0 && !(p.t > (*arr)[*n - 1].t)) {
			double back = (*arr)[*n - 1].t - p.t;
			if (back > TUM_MAX_BACKSTEP_S) {
				set_err(
				    err, errlen,
				    "%s:%zu: timestamp %.6f is %.3g s behind line %zu's (a clock "
				    "jump?)",
				    path, lineno, p.t, back, last_line);
				return -EINVAL;
			}
			if (*dropped >= TUM_MAX_DROPPED) {
				set_err(err, errlen, "%s:%zu: more than %zu lines dropped", path,
				        lineno, TUM_MAX_DROPPED);
				return -EFBIG;
			}
			if (++run > TUM_MAX_DROP_RUN) {
				set_err(err, errlen,
				        "%s:%zu: %zu lines in a row do not advance the time of "
				        "line %zu",
				        path, lineno, run, last_line);
				return -EINVAL;
			}
			(*dropped)++;
			continue;
		}
		if (*n >= TUM_MAX_POSES) {
			set_err(err, errlen, "%s:%zu: more than %zu poses", path, lineno,
			        TUM_MAX_POSES);
			return -EFBIG;
		}
		int r = push_pose(arr, n, &cap, p);
		if (r < 0) {
			set_err(err, errlen, "%s:%zu: out of memory", path, lineno);
			return r;
		}
		run = 0;
		last_line = lineno;
	}
	switch (rc) {
	case 0:
		return 0;
	case -EILSEQ:
		set_err(err, errlen, "%s:%zu: NUL byte: not a text file", path, lineno + 1);
		return -EINVAL;
	case -E2BIG:
		if (total > TUM_MAX_BYTES) {
			set_err(err, errlen, "%s:%zu: file longer than %zu bytes", path, lineno + 1,
			        TUM_MAX_BYTES);
		} else {
			set_err(err, errlen, "%s:%zu: line longer than %zu bytes", path, lineno + 1,
			        TUM_MAX_LINE);
		}
		return -EFBIG;
	default:
		set_err(err, errlen, "%s:%zu: read error", path, lineno + 1);
		return -EIO;
	}
}

extern "C" int he_tum_read(const char *path, he_pose **ret_poses, size_t *ret_n,
                           size_t *ret_dropped, char *err, size_t errlen)
{
	he_pose *arr = nullptr;
	size_t n = 0, dropped = 0;
	int ret = 0;
	FILE *f = nullptr;
	try {
		if (!path || !ret_poses || !ret_n) {
			set_err(err, errlen, "he_tum_read: NULL argument");
			return -EINVAL;
		}
		f = fopen(path, "r");
		if (!f) {
			ret = -errno;
			set_err(err, errlen, "%s: %s", path, strerror(errno));
			goto cleanup;
		}
		ret = tum_read_stream(f, path, &arr, &n, &dropped, err, errlen);
		if (ret < 0) {
			goto cleanup;
		}
		if (n == 0) {
			set_err(err, errlen, "%s:1: no pose in file", path);
			ret = -ENODATA;
			goto cleanup;
		}
		*ret_poses = arr;
		*ret_n = n;
		if (ret_dropped) {
			*ret_dropped = dropped;
		}
		arr = nullptr;
	} catch (...) {
		set_err(err, errlen, "%s: internal error", path ? path : "?");
		ret = -EIO;
	}
cleanup:
	if (f) {
		fclose(f);
	}
	free(arr);
	return ret;
}

// Writes to PATH.tmp.PID in the same directory, flushed to disk, renamed
// over path only when complete: a failed or interrupted write leaves an
// existing file as it was.
extern "C" int he_tum_write(const char *path, const he_pose *poses, size_t n, const char *comment,
                            char *err, size_t errlen)
{
	if (!path || (!poses && n > 0)) {
		set_err(err, errlen, "he_tum_write: NULL argument");
		return -EINVAL;
	}
	char tmp[4096];
	if (snprintf(tmp, sizeof(tmp), "%s.tmp.%d", path, (int)getpid()) >= (int)sizeof(tmp)) {
		set_err(err, errlen, "%s: path too long", path);
		return -ENAMETOOLONG;
	}
	FILE *f = fopen(tmp, "w");
	if (!f) {
		int e = errno;
		set_err(err, errlen, "%s: %s", path, strerror(e));
		return -e;
	}
	if (comment && *comment) {
		fprintf(f, "# %s\n", comment);
	}
	fprintf(f, "# timestamp tx ty tz qx qy qz qw\n");
	for (size_t i = 0; i < n; i++) {
		const he_pose &p = poses[i];
		double sg = p.q[0] < 0 ? -1 : 1;
		fprintf(f, "%.9f %.17g %.17g %.17g %.17g %.17g %.17g %.17g\n", p.t, p.p[0], p.p[1],
		        p.p[2], sg * p.q[1], sg * p.q[2], sg * p.q[3], sg * p.q[0]);
	}
	errno = 0;
	bool bad = fflush(f) != 0 || ferror(f) || fsync(fileno(f)) != 0;
	int e = errno ? errno : EIO;
	if ((fclose(f) != 0) | bad) {
		e = errno && !bad ? errno : e;
		unlink(tmp);
		set_err(err, errlen, "%s: write error: %s", path, strerror(e));
		return -e;
	}
	if (rename(tmp, path) != 0) {
		e = errno;
		unlink(tmp);
		set_err(err, errlen, "%s: %s", path, strerror(e));
		return -e;
	}
	return 0;
}

extern "C" int he_interp_pose(const he_pose *traj, size_t n, double t, double max_gap_s,
                              he_pose *ret_pose)
{
	if (!traj || n == 0 || !ret_pose || !std::isfinite(t)) {
		return -EINVAL;
	}
	if (t < traj[0].t || t > traj[n - 1].t) {
		return -ERANGE;
	}
	// First sample with time > t (upper bound), then i = that - 1.
	size_t lo = 0, hi = n;
	while (lo < hi) {
		size_t mid = lo + (hi - lo) / 2;
		if (traj[mid].t <= t) {
			lo = mid + 1;
		} else {
			hi = mid;
		}
	}
	size_t i = lo - 1;
	if (i + 1 >= n || traj[i].t == t) {
		*ret_pose = traj[i];
		ret_pose->t = t;
		return 0;
	}
	const he_pose &a = traj[i], &b = traj[i + 1];
	if (b.t - a.t > max_gap_s) {
		return -EAGAIN;
	}
	double u = (t - a.t) / (b.t - a.t);
	Eigen::Quaterniond q = he::pose_quat(a).slerp(u, he::pose_quat(b)).normalized();
	he_pose r;
	r.t = t;
	for (int k = 0; k < 3; k++) {
		r.p[k] = a.p[k] + u * (b.p[k] - a.p[k]);
	}
	r.q[0] = q.w();
	r.q[1] = q.x();
	r.q[2] = q.y();
	r.q[3] = q.z();
	*ret_pose = r;
	return 0;
}

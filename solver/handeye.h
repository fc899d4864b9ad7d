/*
 * handeye.h: the solver library's C API (extended hand-eye calibration after
 * Schmidt, Vogt, Niemann 2005, the standard methods, data selection, time
 * offset, uncertainty, residuals, and structure-from-motion).
 *
 * Conventions (read these once, they hold for every function below):
 *  - Units are metres, seconds and radians. Quaternions are Hamilton, unit
 *    norm, stored [w, x, y, z].
 *  - T_a_b maps a point from frame b into frame a. A he_pose of the hand
 *    stream is T_tracker_marker(t); of the eye stream T_world_camera(t), in an
 *    arbitrary world frame and unit of length. The result is T_marker_camera,
 *    with T_tracker_marker(t + d) T_marker_camera = S T_world_camera(t), S an
 *    unknown similarity, metres = scale_m_per_eye_unit * eye units and
 *    d = time_offset_s (a camera timestamp t is the tracker's t + d).
 *  - Return values: 0 on success, a negative errno value on failure (-EINVAL
 *    bad input, -ENOMEM, -EIO, -ENOENT, -ENODATA too little data). Outputs are
 *    named ret_* and are left untouched on failure. A human-readable message
 *    for the last failure is written to the caller's err buffer (where the
 *    function takes one) or kept in the handle (he_*_errmsg).
 *  - Ownership: the caller owns every input and may free it as soon as the
 *    call returns; the library copies what it keeps. Objects made by
 *    he_*_new are freed by the matching he_*_free, which accepts NULL.
 *    Arrays the library allocates for the caller are freed with he_free().
 *  - No C++ exception ever crosses this API; no function aborts the process
 *    on bad input. Functions are thread-safe on distinct handles.
 */
#ifndef HANDEYE_H
#define HANDEYE_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

/* ---------------------------------------------------------------- poses */

/* One timestamped rigid pose T_frame_body: p is the translation, q=[w,x,y,z]. */
typedef struct he_pose {
	double t;    /* timestamp, seconds, in the stream's own clock */
	double p[3]; /* translation */
	double q[4]; /* rotation, Hamilton unit quaternion [w, x, y, z] */
} he_pose;

/* Frees memory the library allocated for the caller (NULL is fine). */
void he_free(void *ptr);

/*
 * Sets up the logging of the libraries under the solver (glog, as Ceres uses
 * it): nothing below FATAL is printed and no log file is written, since the
 * solver reports every failure as a status and a reason; the environment
 * variable HANDEYE_GLOG=1 keeps glog's defaults (to stderr) for debugging.
 * Call once, first thing in main().
 */
void he_init_logging(const char *argv0);

/*
 * Reads a TUM trajectory file ("timestamp tx ty tz qx qy qz qw", '#'
 * comments). Lines whose timestamp does not increase are dropped and counted
 * in *ret_dropped. A line that does not parse, a non-finite value or a
 * quaternion far from unit norm is an error "PATH:LINE: what" in err.
 * Quaternions are normalised. On success *ret_poses (free with he_free) holds
 * *ret_n poses. An empty file (no pose) is -ENODATA.
 */
int he_tum_read(const char *path, he_pose **ret_poses, size_t *ret_n, size_t *ret_dropped,
                char *err, size_t errlen);

/* Writes poses as a TUM file (w >= 0 printed as qx qy qz qw). */
int he_tum_write(const char *path, const he_pose *poses, size_t n, const char *comment, char *err,
                 size_t errlen);

/*
 * Interpolates a trajectory (timestamps increasing) at time t: linear in
 * position, SLERP in rotation. Refused (-ERANGE) outside the trajectory, and
 * (-EAGAIN) when the two neighbouring samples are more than max_gap_s apart.
 */
int he_interp_pose(const he_pose *traj, size_t n, double t, double max_gap_s, he_pose *ret_pose);

/* ---------------------------------------------------------------- solve */

/* Data selection of relative movements. */
enum he_select {
	HE_SELECT_VQ = 0,  /* vector-quantization selection (Schmidt et al. VMV 2004) */
	HE_SELECT_ALL = 1, /* consecutive pairs of all associated poses */
};

/* Outcome of a calibration. */
enum he_status {
	HE_STATUS_OK = 0,       /* passed the quality gate: publishable */
	HE_STATUS_REJECTED = 1, /* computed, but the quality gate refused it (reason says why) */
	HE_STATUS_FAILED = 2,   /* could not be computed (reason says why) */
};

/* Options of he_solve. Initialise with he_solve_options_init(). */
typedef struct he_solve_options {
	const char *method;         /* a name of he_method_names(), NULL = the best method */
	int time_offset_auto;       /* 1: estimate the offset; 0: use time_offset_s as given */
	double time_offset_s;       /* the fixed offset (auto = 0), the prior centre (auto = 1) */
	double time_offset_range_s; /* auto: search |d - time_offset_s| <= range; default 0.5 */
	int scale_estimate;         /* 1: estimate scale; 0: fixed at scale_fixed */
	double scale_fixed;         /* metres per eye unit when not estimated; default 1 */
	int select;                 /* enum he_select, default HE_SELECT_VQ */
	int max_pairs;              /* cap on relative movements used; default 200 */
	double max_gap_s;           /* refuse hand interpolation across larger gaps; default 0.1 */
	unsigned seed;              /* seeds every random choice (selection, residual sampling) */
	/* quality gate (defaults from he_solve_options_init, derived in the README) */
	int gate_min_pairs;             /* fewer pairs: rejected; default 20 */
	double gate_min_rot_deg;        /* required rotation of the movements; default 10 */
	double gate_min_axis_angle_deg; /* required spread between rotation axes; default 15 */
	double gate_max_residual_rot_deg;
	double gate_max_residual_trans_rel;
	double gate_max_sigma_rot_deg;
	double gate_max_sigma_trans_mm;
	/* extension (data-derived gate): the residual limits above are raised to this
	 * factor times what the streams' own noise (their roughness against their own
	 * smooth motion) predicts for the same movements, where that is larger; 0:
	 * the limits above only. Default 2 (docs/gate.md). */
	double gate_residual_noise_factor;
} he_solve_options;

/* Fills o with the defaults documented above. */
void he_solve_options_init(he_solve_options *o);

/* A calibration result: the fields of the result JSON of INTERFACES.md. */
typedef struct he_result {
	int status;                   /* enum he_status */
	char reason[256];             /* empty when ok; else what to do about it */
	char method[32];              /* method name */
	double T_marker_camera[4][4]; /* row-major homogeneous transform */
	double q_marker_camera[4];    /* [w, x, y, z], w >= 0 */
	double t_marker_camera_m[3];  /* metres */
	double scale_m_per_eye_unit;
	double time_offset_s;
	double residual_rot_deg;    /* Sect. 5 error measure: mean rotation error */
	double residual_trans_rel;  /* Sect. 5: mean relative translation error */
	double sigma_rot_deg;       /* sqrt(trace(cov of rotation vector)), degrees */
	double sigma_trans_mm;      /* sqrt(trace(cov of translation)), mm */
	double sigma_scale_rel;     /* relative standard deviation of the scale, 0 if fixed */
	double sigma_time_offset_s; /* standard deviation of the offset, 0 if fixed */
	int pairs_used;             /* relative movements (or absolute pairs) used */
	int outliers;               /* eye poses/movements rejected as outliers */
	double elapsed_ms;          /* wall time of the solve */
	double t_first, t_last;     /* hardware (eye-clock) timestamps of the window used */
	/* extensions (solver pipeline): what the data offered, how the residual was taken */
	double motion_rot_deg;         /* median hand rotation of the movements used, degrees */
	double motion_axis_spread_deg; /* spread of their rotation axes, 2 atan sqrt(l2/l1), deg */
	double motion_info_min;        /* smallest eigenvalue of mean (I - R_A)^T (I - R_A) */
	int residual_pairs;            /* random relative movements in the residual means */
	int residual_excluded;         /* gross outlier movements left out of them */
	int hand_refused;              /* eye poses without a hand pose (gap, outside) */
	double time_offset_peak;       /* auto: angular-speed correlation at the offset, else 0 */
	/* extensions (he_sfm_refine): the tracker-aided bundle adjustment */
	int refined;             /* 1: X, scale and sigma are from he_sfm_refine */
	char refine_note[128];   /* why it was not applied ("" if applied or not run) */
	double refine_shift_deg; /* rotation between the he_solve X and the refined one */
	double refine_shift_mm;  /* translation between them */
	double refine_rms_px;    /* reprojection RMS of the inlier observations */
	double refine_f_px;      /* focal length after it (estimated intrinsics: refined) */
	int refine_frames;       /* frames tied to the tracker */
	int refine_observations; /* image observations used */
	/* extensions (data-derived gate): the residual means the streams' own noise
	 * predicts on the same movements, and the limits the gate applied */
	double residual_pred_rot_deg;
	double residual_pred_trans_rel;
	double residual_limit_rot_deg;
	double residual_limit_trans_rel;
	double noise_hand_rot_deg; /* per axis, from the hand stream's roughness */
	double noise_eye_rot_deg;  /* per axis, from the eye stream's roughness */
	/* extension (he_sfm_refine): the rolling-shutter readout the adjustment
	 * found (first to last row, s; about 0 for a global shutter) */
	double refine_readout_s;
} he_result;

/* The method names he_solve accepts, NULL-terminated; the first is the best method. */
const char *const *he_method_names(void);

/* Opaque solver handle: holds options, workspace and the last error message. */
typedef struct he_solver he_solver;

/* Makes a solver with a copy of *opt (NULL = defaults). NULL on ENOMEM or bad options. */
he_solver *he_solver_new(const he_solve_options *opt);

/* Frees a solver (NULL is fine). */
void he_solver_free(he_solver *s);

/* The message of the solver's last failure ("" if none). Owned by the solver. */
const char *he_solver_errmsg(const he_solver *s);

/*
 * Calibrates from a hand stream (T_tracker_marker, tracker clock) and an eye
 * stream (T_world_camera, camera clock). Streams need not be synchronous;
 * timestamps must increase. Returns 0 and fills *ret whenever a result object
 * can be produced (its status may be rejected or failed, with a reason);
 * -EINVAL for malformed input (NaN, unsorted, bad quaternion).
 */
int he_solve(he_solver *s, const he_pose *hand, size_t n_hand, const he_pose *eye, size_t n_eye,
             he_result *ret);

/*
 * Runs every method of he_method_names() on the same associated data; fills
 * up to cap results (in that order) and *ret_n. The time offset and the
 * selection are shared, found once.
 */
int he_solve_all(he_solver *s, const he_pose *hand, size_t n_hand, const he_pose *eye, size_t n_eye,
                 he_result *ret_results, size_t cap, size_t *ret_n);

/*
 * Writes r as the result JSON of INTERFACES.md into buf (NUL-terminated).
 * With all != NULL and n_all > 0 the object also holds "all": [...].
 * Returns the length written, or -ENOSPC if buf is too small.
 */
int he_result_to_json(const he_result *r, const he_result *all, size_t n_all, char *buf,
                      size_t len);

/* ---------------------------------------------------------- diagnostics */
/*
 * What the calibration report (report/report.h) draws, from the streams and a
 * result (solver/diagnostics.cc). The eye stream may hold segments
 * (INTERFACES.md): eye_segment, where given, holds one segment number per eye
 * pose (non-decreasing); NULL is one segment. Nothing is related across
 * segments. Hand poses are interpolated as he_interp_pose does (linear +
 * SLERP, refused across gaps over max_gap_s).
 */

/* How a frame stands in he_frame_fits. */
enum he_frame_class {
	HE_FRAME_USED = 0,    /* agrees with the other frames of its segment */
	HE_FRAME_OUTLIER = 1, /* beyond the 99.99 % bound of the noise the fit found */
	HE_FRAME_NO_HAND = 2, /* no hand pose at t + d (tracker gap, outside its span) */
	HE_FRAME_NO_FIT = 3,  /* its segment has too few frames with a hand pose to align */
};

/* One eye pose against the hand through a result's X (see he_frame_fits). */
typedef struct he_frame_fit {
	double t;         /* eye timestamp, camera clock */
	int segment;      /* its eye segment */
	int cls;          /* enum he_frame_class */
	double p_hand[3]; /* position of T_tracker_marker(t + d) X, metres, tracker frame */
	double p_eye[3];  /* position of S T_world_camera(t), metres, tracker frame */
	double rot_deg;   /* angle between the two orientations, degrees */
	double trans_mm;  /* |p_hand - p_eye|, mm */
} he_frame_fit;

/*
 * Maps every eye pose into the tracker frame: with X, scale and d of r
 * (status ok or rejected; a failed result has no X: -EINVAL), one similarity
 * S per segment is fitted (rotation by the chordal mean, translation by the
 * mean at r's scale; with several segments, each reconstructed in a unit of
 * its own, every segment's scale is fitted too), the frames whose 6-vector residual is beyond the
 * chi-square (6 dof) 99.99 % bound of the robust noise estimate are marked
 * outliers and S refitted without them (twice). Fills ret[0..n_eye) and
 * *ret_outliers (may be NULL). -EINVAL for bad arguments or malformed poses.
 */
int he_frame_fits(const he_pose *hand, size_t n_hand, const he_pose *eye, size_t n_eye,
                  const int *eye_segment, const he_result *r, double max_gap_s, he_frame_fit *ret,
                  size_t *ret_outliers);

/*
 * The angular-speed correlation behind the automatic time offset
 * (timeoffset.cc's measure: speeds over eye intervals of 0.12 s, gross eye
 * outliers left out, spikes clipped, intervals within one segment), as a
 * curve: ret_ncc[k] is the normalised cross-correlation at the offset
 * ret_lag_s[k] = centre_s - range_s + k step_s, for offsets up to
 * centre_s + range_s (NAN where the hand overlaps fewer than 20 intervals or
 * 30 % of them, the coarse search's rule).
 * Fills up to cap points and *ret_n. -EINVAL for bad arguments, -ENODATA if
 * the eye stream has fewer than 20 intervals.
 */
int he_offset_curve(const he_pose *hand, size_t n_hand, const he_pose *eye, size_t n_eye,
                    const int *eye_segment, double centre_s, double range_s, double step_s,
                    double max_gap_s, double *ret_lag_s, double *ret_ncc, size_t cap,
                    size_t *ret_n);

/*
 * The speeds that he_offset_curve correlates, at offset d: for every eye
 * interval, its start time (camera clock), the eye's angular speed and the
 * hand's over the same interval shifted by d (NAN where the hand cannot be
 * interpolated), degrees per second. Fills up to cap and *ret_n; -EINVAL for
 * bad arguments, -ENODATA without intervals.
 */
int he_angular_speeds(const he_pose *hand, size_t n_hand, const he_pose *eye, size_t n_eye,
                      const int *eye_segment, double d, double max_gap_s, double *ret_t,
                      double *ret_eye_dps, double *ret_hand_dps, size_t cap, size_t *ret_n);

/* One relative hand rotation (see he_motion_axes). */
typedef struct he_motion_axis {
	double axis[3];   /* unit rotation axis in the marker frame, z >= 0 (axis ~ -axis) */
	double angle_deg; /* rotation angle, degrees */
} he_motion_axis;

/*
 * The rotation axes the recording offers: relative rotations
 * R_A = R_i^T R_j of the hand between pairs of instants drawn at random
 * (seed), those at the eye timestamps + d of one segment when n_eye > 0, else
 * the hand poses themselves; pairs rotating less than min_angle_deg are not
 * drawn (their axis is noise). Fills up to cap and *ret_n (fewer if the
 * motion offers fewer). -EINVAL for bad arguments.
 */
int he_motion_axes(const he_pose *hand, size_t n_hand, const he_pose *eye, size_t n_eye,
                   const int *eye_segment, double d, double max_gap_s, double min_angle_deg,
                   unsigned seed, he_motion_axis *ret, size_t cap, size_t *ret_n);

/* ------------------------------------------------------------- guidance */

/* What the person moving the scope should do next (he_guide). */
enum he_guide_hint {
	HE_GUIDE_NO_POSES = 0,      /* no tracked poses in the window */
	HE_GUIDE_KEEP_TRACKED = 1,  /* too few frames of the window have a pose */
	HE_GUIDE_KEEP_MOVING = 2,   /* too few distinct movements yet */
	HE_GUIDE_SECOND_AXIS = 3,   /* one rotation axis only (axis unknown: no X given) */
	HE_GUIDE_OWN_AXIS = 4,      /* one axis only, not the scope's own: turn about it */
	HE_GUIDE_TILT_SIDEWAYS = 5, /* one axis only, the scope's own: tilt sideways */
	HE_GUIDE_TILT_FURTHER = 6,  /* the movements rotate too little */
	HE_GUIDE_MOVE_SIDEWAYS = 7, /* the camera hardly translates: no parallax, no scale */
	HE_GUIDE_ENOUGH = 8,        /* the motion meets every criterion: calibrate now */
};

/* The motion of a window against the criteria a calibration of it must meet. */
typedef struct he_guidance {
	int hint;        /* enum he_guide_hint: the first criterion not met, in the gate's order */
	char text[80];   /* the hint for the console, e.g. "tilt the scope further" */
	double progress; /* 0..1: the least met criterion's fraction (1: every one met) */
	int pairs;       /* movements the selection finds, need o->gate_min_pairs */
	double median_rot_deg;   /* their median rotation, need o->gate_min_rot_deg */
	double axis_spread_deg;  /* their axes' spread, need o->gate_min_axis_angle_deg */
	double baseline_mm;      /* the camera's largest displacement, need min_baseline_m */
	double tracked_fraction; /* as given */
} he_guidance;

/*
 * Guidance while collecting: runs the calibration's own data selection
 * (he_solve's, options o: HE_SELECT_VQ, max_pairs, seed) and the motion part
 * of its quality gate on the hand poses of a window alone, sampled at
 * sample_hz (the rate frames are kept at) as the eye stream would be, with
 * the eye's movements those of the camera through x (T_marker_camera, e.g. a
 * previous calibration of the same scope; NULL: unknown, taken as identity,
 * so the scope's own axis cannot be told and the hint says "a second axis").
 * A window passes when: the tracked fraction reaches min_tracked_fraction
 * (the daemon's pairing rule), the selection finds gate_min_pairs movements,
 * their axes spread gate_min_axis_angle_deg, their median rotation reaches
 * gate_min_rot_deg, and the camera moves by min_baseline_m between two poses
 * (the parallax the reconstruction needs to start: see docs/guidance.md).
 * progress is the smallest of the five ratios measured/needed, clipped to 1.
 * Returns 0, or -EINVAL for bad arguments.
 */
int he_guide(const he_pose *hand, size_t n, double sample_hz, double tracked_fraction,
             double min_tracked_fraction, double min_baseline_m, const he_pose *x,
             const he_solve_options *o, he_guidance *ret);

/* ------------------------------------------------------------------ sfm */

/* Pinhole camera with OpenCV's distortion model. */
typedef struct he_camera {
	int width, height;     /* pixels */
	double fx, fy, cx, cy; /* pixels; (0,0) is the centre of the first pixel */
	double dist[8];        /* k1 k2 p1 p2 k3 k4 k5 k6 (OpenCV order) */
	int n_dist;            /* how many of dist are used (0, 4, 5 or 8) */
} he_camera;

/*
 * Reads an OpenCV FileStorage camera.yaml (image_width, image_height,
 * camera_matrix, distortion_coefficients). Errors name the file in err.
 */
int he_camera_read(const char *path, he_camera *ret_cam, char *err, size_t errlen);

/* One 8-bit grayscale frame. The library copies what it keeps. */
typedef struct he_image {
	double t;          /* camera timestamp, seconds */
	int width, height; /* pixels */
	int stride;        /* bytes per row */
	const uint8_t *data;
} he_image;

/* Options of the structure-from-motion pipeline. Initialise with he_sfm_options_init(). */
typedef struct he_sfm_options {
	int max_features; /* corners tracked at once; default 400 */
	int max_frames;   /* capacity of frames added; default 1200 */
	unsigned seed;
	int threads; /* worker threads for bundle adjustment; default 2 */
	/* extension: without camera.yaml the principal point is taken at the
	 * image centre; its standard deviation per axis (pixels, the camera
	 * head's mounting tolerance) enters he_sfm_refine's sigma (docs/sigma.md).
	 * Default HE_PP_TOLERANCE_PX; 0 leaves it out. Unused with a camera. */
	double pp_tolerance_px;
} he_sfm_options;

/* Default of he_sfm_options.pp_tolerance_px (docs/sigma.md). */
#define HE_PP_TOLERANCE_PX 5.0
/* Upper bound accepted by he_sfm_new. */
#define HE_PP_TOLERANCE_MAX_PX 100.0

void he_sfm_options_init(he_sfm_options *o);

/* Summary of a reconstruction (the JSON of `handeye sfm`). */
typedef struct he_sfm_summary {
	int frames_in;
	int frames_registered;
	int tracks;           /* feature tracks made */
	int points;           /* 3-D points in the final reconstruction */
	double reproj_rms_px; /* final bundle adjustment RMS reprojection error */
	int intrinsics_known; /* 1: from camera.yaml; 0: estimated */
	double fx_estimated;  /* focal length used/estimated, pixels */
	double elapsed_ms;
	char message[256]; /* which frames were not registered and why, or a failure */
	/* extensions (sfm engineer) */
	double k1_estimated, k2_estimated; /* radial distortion estimated without camera.yaml */
	double track_ms;                   /* feature tracking time spent in he_sfm_add_frame */
	int init_frames[2];                /* the initial keyframe pair */
	int observations; /* 2-D observations used by the final bundle adjustment */
	/* extensions (real footage): motion blur and the broken chain */
	int frames_blurred;      /* frames whose sharpness is a low outlier of the session's */
	double sharpness_median; /* median variance of the Laplacian over the frames */
	double blur_threshold;   /* below it a frame counts as blurred (not a keyframe) */
	int segments;            /* reconstruction segments of the chain (1: unbroken) */
	int segment_frames;      /* frames registered in any segment */
	/* extensions (real footage): features re-found by descriptor */
	int tracks_relinked; /* new tracks that continue a track KLT lost (ORB match) */
	int relinked_shared; /* of them, sharing that track's point in the returned reconstruction
	                      */
} he_sfm_summary;

typedef struct he_sfm he_sfm;

/* Makes a reconstruction context; cam may be NULL (intrinsics then estimated). */
he_sfm *he_sfm_new(const he_sfm_options *opt, const he_camera *cam);
void he_sfm_free(he_sfm *s);
const char *he_sfm_errmsg(const he_sfm *s);

/*
 * Adds the next frame (timestamps increasing, all frames the same size):
 * features are tracked incrementally here, so a live caller spreads the cost.
 * -EINVAL for a frame of the wrong size or time, -ENOSPC past max_frames.
 */
int he_sfm_add_frame(he_sfm *s, const he_image *img);

/*
 * Pipelined tracking (docs/pipeline.md): a live caller adds frames as they
 * come and keeps s bounded by dropping those before time t; the features
 * alive go on being tracked. Returns the number of frames dropped, or
 * -EINVAL. A reconstruction held by s is dropped with them.
 */
int he_sfm_forget_before(he_sfm *s, double t);

/*
 * A new handle over the frames of s with time in [t0, t1], their times
 * moved by -t_shift, and s's options and camera: their tracks are clipped
 * to them, as if tracking had started at the first with the features then
 * alive. Ready for he_sfm_run, he_sfm_solve and he_sfm_refine; s is not
 * changed and goes on. *ret_n (may be NULL): frames taken. NULL on bad
 * arguments or ENOMEM. Free with he_sfm_free.
 */
he_sfm *he_sfm_window(const he_sfm *s, double t0, double t1, double t_shift, size_t *ret_n);

/*
 * Reconstructs the camera trajectory from the frames added so far. Fills up
 * to cap poses T_world_camera (one per registered frame, in time order),
 * *ret_n, and *ret_summary (may be NULL). -ENODATA if nothing could be
 * reconstructed (summary.message says why).
 */
int he_sfm_run(he_sfm *s, he_pose *ret_poses, size_t cap, size_t *ret_n,
               he_sfm_summary *ret_summary);

/*
 * After he_sfm_run: "" if frame i (0-based, in the order added) was
 * registered, else why not. NULL if i is out of range. Owned by s, valid
 * until the next he_sfm_run or he_sfm_free.
 */
const char *he_sfm_frame_note(const he_sfm *s, size_t i);

/*
 * Tracker-aided bundle adjustment of a hand-eye result r (he_solve on the
 * poses of the last he_sfm_run of s, status ok or rejected; a failed one is
 * left alone). Every registered frame's camera is tied to the tracker:
 * T_tracker_camera(i) = H(t_i + d) Exp(e_i) X, H the hand stream
 * (T_tracker_marker, tracker clock) interpolated at r's time offset d,
 * refused across gaps over max_gap_s; e_i the hand pose's error with a
 * Gaussian prior of the tracker's noise, estimated from the hand stream's
 * second differences. X, the e_i, the scene points (metric, tracker frame)
 * and, when the intrinsics are estimated, f, k1, k2 are adjusted on the
 * image observations (Huber loss, outliers dropped at the 99 % bound of the
 * noise found). On success r's X, q, t, scale and sigma (covariance of X from
 * the adjustment) are replaced, r->refined = 1 and the refine_* fields are
 * set; if the adjustment fails, r keeps its values and r->refine_note says
 * why; if the adjusted X disagrees with r's beyond 5 combined sigmas, r keeps
 * its values, the note says so, and an ok result becomes rejected with the
 * reason (two estimates from the same data that disagree: neither is
 * trusted). The adjusted sigma is held to the gate's sigma limits (those of
 * the last he_sfm_solve on s, else the defaults): an ok result above them
 * becomes rejected with the gate's reason. Returns 0 (refined or noted),
 * -EINVAL for bad arguments, -ENODATA if s holds no reconstruction.
 */
int he_sfm_refine(he_sfm *s, const he_pose *hand, size_t n_hand, double max_gap_s, he_result *r);

/*
 * Hand-eye solve (he_solve with options o, NULL = defaults) on the last
 * he_sfm_run of s. One reconstruction segment: he_solve on its poses (those
 * he_sfm_run returned). A broken chain: every segment of at least 10 poses
 * takes part with its own similarity (rotation, translation, scale) to the
 * tracker, sharing X and the time offset (R_X from the movements within the
 * segments, the similarities fitted on X, he_solve on the joined stream in
 * the tracker frame, refitted until X settles); s then holds the joined
 * reconstruction, so that he_sfm_refine adjusts all segments together.
 * *ret_segments, *ret_frames (either may be NULL): segments and eye poses
 * in the solve. Returns as he_solve (its message: he_sfm_errmsg); -ENODATA if
 * s holds no reconstruction.
 */
int he_sfm_solve(he_sfm *s, const he_solve_options *o, const he_pose *hand, size_t n_hand,
                 he_result *ret, int *ret_segments, int *ret_frames);

/* ------------------------------------------------------------ live check */
/*
 * The camera's rotation between two frames measured from the images alone
 * (solver/check.cc), for handeyed's live consistency check (docs/check.md).
 * Corners of frame a are tracked into frame b (pyramidal KLT, started where
 * the prior rotation puts them, kept if the backward track returns), the
 * essential matrix is found by RANSAC on the undistorted points, and
 * (R, t) refined by Gauss-Newton on the Sampson distances; its covariance is
 * the inverse information scaled by the residuals' own variance (n - 5
 * degrees of freedom), with a Gaussian prior on the translation's direction
 * (from the tracker) so that a motion with little translation stays
 * defined. The rotation is never pulled towards the prior rotation: that
 * only starts the feature tracking.
 */

/* Options of he_check_rotation. Initialise with he_check_options_init(). */
typedef struct he_check_options {
	int max_features;       /* corners detected in frame a; default 200 */
	double min_distance_px; /* between corners; default 12 */
	int min_inliers;        /* fewer: -ENODATA; default 30 */
	double ransac_px;       /* RANSAC threshold on the epipolar distance; default 1.0 */
	double fb_max_px;       /* forward-backward KLT disagreement kept; default 0.5 */
} he_check_options;

void he_check_options_init(he_check_options *o);

/* What he_check_rotation measured. */
typedef struct he_check_measure {
	double R_ba[3][3]; /* x_b = R_ba x_a + t (camera a to camera b), row-major */
	double t_ba[3];    /* unit translation direction, camera b frame */
	double cov[3][3];  /* covariance of w in R_ba = exp([w]x) R_est, rad^2 */
	int features;      /* corners tracked both ways */
	int inliers;       /* used in the refinement */
	double rms_px;     /* RMS Sampson distance of the inliers, pixels */
	double sigma_px;   /* their noise estimate (n - 5 degrees of freedom), pixels */
	double elapsed_ms; /* wall time */
	/* the joint covariance of (w, u): R_ba = exp([w]x) R_est and t_ba the
	   normalised t_est + u[0] b1 + u[1] b2, b1 = t_basis[0], b2 = t_basis[1]
	   (unit, orthogonal to t_ba); rad^2. cov is its top-left 3x3 block. Without
	   a translation prior the translation direction is the images' own (a
	   measurement to compare with a prediction); with one it is pulled to it. */
	double cov5[5][5];
	double t_basis[2][3];
} he_check_measure;

typedef struct he_check he_check;

/* A checker for images of camera cam (copied); NULL on ENOMEM or a bad camera. */
he_check *he_check_new(const he_camera *cam, const he_check_options *o);

/* Frees (NULL is fine). */
void he_check_free(he_check *c);

/* The message of the last failure ("" if none). */
const char *he_check_errmsg(const he_check *c);

/*
 * Measures the rotation from frame a to frame b (both of the camera's size).
 * R_prior (row-major R_ba, or NULL) starts the tracking; t_prior (the
 * expected translation direction in camera b, or NULL) with t_sigma_rad
 * (its standard deviation as an angle; <= 0 or NULL prior: none) is the
 * prior of the refinement. -EINVAL bad input, -ENODATA too few features or
 * inliers (message says which), 0 and *ret otherwise.
 */
int he_check_rotation(he_check *c, const he_image *a, const he_image *b, const double *R_prior,
                      const double *t_prior, double t_sigma_rad, he_check_measure *ret);

#ifdef __cplusplus
}
#endif

#endif /* HANDEYE_H */

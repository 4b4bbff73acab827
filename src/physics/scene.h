/* scene — a simulated EM tracking room: transmitter pose, metal objects, a plane,
 * transmitter/sensor imperfections, noise, and the unknown rigid offset between the
 * tracker base frame and the user's frame. Scenes are small text files; the bundled
 * ones ("clean", "low-warp", "high-warp", "large", "smooth") are compiled in.
 *
 * Contract used by tcal-sim, the daemon's built-in sim device and the tests. */
#ifndef TCP_SCENE_H
#define TCP_SCENE_H

#include "trackcal/calib.h"
#include <stddef.h>
#include <stdint.h>

typedef struct tcp_scene tcp_scene;

/* Load a bundled scene by name, or a scene file by path. err gets "file:line: ..." on failure. */
int tcp_scene_load(const char *name_or_path, tcp_scene **out_scene, char *err, size_t errlen);
/* Parse scene text (pure; name is used in messages). */
int tcp_scene_parse(const char *text, size_t len, const char *name, tcp_scene **out_scene,
                    char *err, size_t errlen);
void tcp_scene_destroy(tcp_scene *scene);

/* Names of the bundled scenes, NULL-terminated. */
const char *const *tcp_scene_builtin_names(void);

/* Re-seed the scene's noise generator. */
void tcp_scene_seed(tcp_scene *scene, uint64_t seed);

/* What the tracker reports (in its base frame) for a sensor whose true pose in the user's
 * frame is truth: distorted field + noise through the ideal solver. with_noise = 0 gives the
 * noiseless distorted reading. Returns TC_OK, or TC_ERR_ARG if the pose is unusable
 * (e.g. at the transmitter). */
int tcp_scene_measure(tcp_scene *scene, const tc_pose *truth, int with_noise, tc_pose *out_reported);

/* The grid the scene suggests: dims, spacing and origin (user frame), for "tcal-sim grid"
 * defaults. */
void tcp_scene_grid(const tcp_scene *scene, int out_dim[3], double *out_spacing, tc_vec3 *out_origin);

/* The sensor's true constant orientation during grid acquisition (q_correct). */
tc_quat tcp_scene_q_correct(const tcp_scene *scene);

/* --- extensions (tcal-sim, tests) --- */

/* The bundled scene's text, or NULL if name is not bundled. */
const char *tcp_scene_builtin_text(const char *name);

/* The scene's name (bundled name, or the name/path it was parsed under). */
const char *tcp_scene_name(const tcp_scene *scene);
/* The scene file's "seed" (1 if none). */
uint64_t tcp_scene_default_seed(const tcp_scene *scene);
/* Which sign of the ambiguous direction the tracker picks (tcp_hemisphere in emfield.h). */
int tcp_scene_hemisphere(const tcp_scene *scene);

/* The scene in its own file format, canonical and lossless (%.17g): parse(format(s)) gives
 * the same scene. Returns the length needed (like snprintf), or -1 on error. */
int tcp_scene_format(const tcp_scene *scene, char *buf, size_t len);

/* One acquisition's apparatus error: the pose the sensor really has when the operator
 * believes it is at nominal ("jitter" line; LEGO play, small environment changes). This is
 * what is left after averaging many readings (paper Table 1). Draws from the noise stream. */
void tcp_scene_jitter(tcp_scene *scene, const tc_pose *nominal, tc_pose *out_true);

/* Average of nsamples noisy readings at truth: positions averaged, quaternions by
 * sign-aligned barycenter + renormalization. Returns TC_OK, TC_ERR_ARG, TC_ERR_NOMEM. */
int tcp_scene_acquire(tcp_scene *scene, const tc_pose *truth, int nsamples, tc_pose *out_reported);

#endif

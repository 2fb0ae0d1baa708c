"""``NAME_rollout.c``: a small C program that rolls the exported field out and prints where it ended.

It is the example of a controller's loop: at each step of ``dt`` it takes
``n = ceil(dt / limit)`` explicit-Euler sub-steps (``limit`` the field's step limit,
:mod:`cdsp.certificates.euler`; the rule of cdsp's rollouts, :mod:`cdsp.primitives.rollout`),
stops once within the tolerance of the goal (a ``cdsp-warp`` model: the Euler steps on its latent
coordinates, where its field is certified, each step's state mapped back by the warp's inverse,
as cdsp's rollouts do), and prints ``steps=... final_distance=...
converged=...`` (for an orientation ``final_angle`` and ``max_norm_error``, the largest
``| |q| - 1 |`` met). Positions take ``x <- x + h f(x)``; orientations are moved on the unit
quaternions by the exponential map, ``q <- exp(omega h / 2) q``, then renormalised, so they stay
unit. Options (all optional)::

    --dt S  --steps N  --tol T  --angle-tol A  --start a,b,..  --goal a,b,..  --start-q w,x,y,z  --goal-q w,x,y,z
    --time N   (time N evaluations of the field instead, print ns_per_eval)

Exit code 0 when it converged, 1 when not, 2 on bad options.
"""

from __future__ import annotations

_COMMON = r"""
#define _POSIX_C_SOURCE 199309L /* clock_gettime under -std=c99 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "NAME.h"

/* A comma-separated list of exactly `size` finite numbers; 0 when it is one. */
static int parse_vector(const char *text, double *out, int size) {
  int i;
  char *end;
  for (i = 0; i < size; ++i) {
    out[i] = strtod(text, &end);
    if (end == text || !isfinite(out[i])) return 1;
    text = end;
    if (i < size - 1) {
      if (*text != ',') return 1;
      ++text;
    }
  }
  return *text != '\0';
}

static int parse_number(const char *text, double *out) {
  char *end;
  *out = strtod(text, &end);
  return end == text || *end != '\0' || !isfinite(*out);
}

/* Explicit-Euler sub-steps per step dt under a step limit (cdsp.certificates.euler.substeps); -1 beyond MAX_SUBSTEPS. */
static long substeps(double dt, double limit) {
  double ratio;
  long n;
  if (isinf(limit)) return 1;
  ratio = limit > 0 ? dt / limit : INFINITY;
  if (!(ratio <= NAME_MAX_SUBSTEPS)) return -1;
  n = (long)ceil(ratio * (1.0 - 1e-12));
  return n < 1 ? 1 : n;
}

static double seconds(void) {
  struct timespec now;
  clock_gettime(CLOCK_MONOTONIC, &now);
  return (double)now.tv_sec + 1e-9 * (double)now.tv_nsec;
}

static int usage(const char *program, const char *problem) {
  fprintf(stderr, "%s: %s\nusage: %s [--dt S] [--steps N] [--tol T] [--angle-tol A] [--start a,b,..] [--goal a,b,..] "
          "[--start-q w,x,y,z] [--goal-q w,x,y,z] [--time N]\n", program, problem, program);
  return 2;
}

"""

_DISTANCE = r"""
static double distance(const double *x, const double *goal, int d) {
  double sum = 0.0;
  int i;
  for (i = 0; i < d; ++i) sum += (x[i] - goal[i]) * (x[i] - goal[i]);
  return sqrt(sum);
}

"""

_QUATERNION = r"""
/* p * q, quaternions (w, x, y, z). */
static void multiply(const double *p, const double *q, double *out) {
  double r[4];
  r[0] = p[0] * q[0] - p[1] * q[1] - p[2] * q[2] - p[3] * q[3];
  r[1] = p[0] * q[1] + p[1] * q[0] + p[2] * q[3] - p[3] * q[2];
  r[2] = p[0] * q[2] - p[1] * q[3] + p[2] * q[0] + p[3] * q[1];
  r[3] = p[0] * q[3] + p[1] * q[2] - p[2] * q[1] + p[3] * q[0];
  memcpy(out, r, sizeof r);
}

/* The rotation angle between two unit quaternions, shortest arc: 2 |log(q conj(goal))| [rad]. */
static double angle(const double *q, const double *goal) {
  double conj[4], r[4];
  conj[0] = goal[0]; conj[1] = -goal[1]; conj[2] = -goal[2]; conj[3] = -goal[3];
  multiply(q, conj, r);
  return 2.0 * atan2(sqrt(r[1] * r[1] + r[2] * r[2] + r[3] * r[3]), fabs(r[0]));
}

/* q <- exp(omega h / 2) q, renormalised; returns | |q| - 1 | after it. */
static double turn(double *q, const double *omega, double h) {
  double a[3], step[4], size, scale, norm;
  int i;
  for (i = 0; i < 3; ++i) a[i] = 0.5 * h * omega[i];
  size = sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2]);
  scale = size < 1e-8 ? 1.0 - size * size / 6.0 : sin(size) / size;
  step[0] = cos(size);
  for (i = 0; i < 3; ++i) step[i + 1] = scale * a[i];
  multiply(step, q, q);
  norm = sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
  for (i = 0; i < 4; ++i) q[i] /= norm;
  norm = sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
  return fabs(norm - 1.0);
}

static int unit(const double *q) {
  return fabs(sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]) - 1.0) <= 1e-6;
}
"""

_OPTIONS = r"""
  int i;
  double dt = 0.01, tol = NAME_DEFAULT_TOL, angle_tol = NAME_DEFAULT_ANGLE_TOL, value;
  long steps = 200000, timed = 0;
  (void)angle_tol;
  for (i = 1; i < argc; ++i) {
    const char *option = argv[i];
    if (i + 1 >= argc) return usage(argv[0], "every option takes a value");
    if (!strcmp(option, "--dt")) {
      if (parse_number(argv[++i], &dt) || !(dt > 0)) return usage(argv[0], "--dt must be a positive number of seconds");
    } else if (!strcmp(option, "--steps")) {
      if (parse_number(argv[++i], &value) || value < 0) return usage(argv[0], "--steps must be a number >= 0");
      steps = (long)value;
    } else if (!strcmp(option, "--time")) {
      if (parse_number(argv[++i], &value) || value < 1) return usage(argv[0], "--time must be a number >= 1");
      timed = (long)value;
    } else if (!strcmp(option, "--tol")) {
      if (parse_number(argv[++i], &tol) || !(tol > 0)) return usage(argv[0], "--tol must be positive");
    } else if (!strcmp(option, "--angle-tol")) {
      if (parse_number(argv[++i], &angle_tol) || !(angle_tol > 0)) return usage(argv[0], "--angle-tol must be positive");
OPTIONS
    } else {
      return usage(argv[0], "unknown option");
    }
  }
"""

_VECTOR_OPTION = r"""    } else if (!strcmp(option, "--OPTION")) {
      if (parse_vector(argv[++i], VARIABLE, SIZE)) return usage(argv[0], "--OPTION takes SIZE comma-separated numbers");"""
_QUATERNION_OPTION = _VECTOR_OPTION + r"""
      if (!unit(VARIABLE)) return usage(argv[0], "--OPTION must be a unit quaternion w,x,y,z");"""


def _option(option: str, variable: str, size: int | str, quaternion: bool = False) -> str:
    text = _QUATERNION_OPTION if quaternion else _VECTOR_OPTION
    return text.replace("OPTION", option).replace("VARIABLE", variable).replace("SIZE", str(size))


# A position program's main: the declarations, the options and the timing loop, then the Euler
# steps (in x, or in a warped model's latent coordinates), then the summary line.
_MAIN_HEAD = r"""
int main(int argc, char **argv) {
  double x[NAME_STATE_DIM] = NAME_DEFAULT_START, goal[NAME_STATE_DIM] = NAME_GOAL, v[NAME_STATE_DIM];
LATENT_DECLARATION  long step, j, n_sub;
  double h, start_time;
  int k, converged = 0;
OPTIONS_BLOCK
  if (timed) {
    start_time = seconds();
    for (step = 0; step < timed; ++step) {
      x[step % NAME_STATE_DIM] += 1e-12;  /* a new state each time */
      if (NAME_velocity(x, goal, v)) return 1;
    }
    printf("ns_per_eval=%.6g evaluations=%ld\n", 1e9 * (seconds() - start_time) / (double)timed, timed);
    return 0;
  }
  n_sub = substeps(dt, NAME_EULER_DT_LIMIT);
  if (n_sub < 0) return usage(argv[0], "--dt is too large for this field's explicit-Euler step limit");
  h = dt / (double)n_sub;
"""

_MAIN_TAIL = r"""  converged = distance(x, goal, NAME_STATE_DIM) <= tol;
  printf("steps=%ld substeps=%ld final_distance=%.17g converged=%d\nx=", step, n_sub,
         distance(x, goal, NAME_STATE_DIM), converged);
  for (k = 0; k < NAME_STATE_DIM; ++k) printf(k ? ",%.17g" : "%.17g", x[k]);
  printf("\n");
  return converged ? 0 : 1;
}
"""

_POSITION_MAIN = _MAIN_HEAD.replace("LATENT_DECLARATION", "") + r"""  for (step = 0; step < steps; ++step) {
    if (distance(x, goal, NAME_STATE_DIM) <= tol) break;
    for (j = 0; j < n_sub; ++j) {
      if (NAME_velocity(x, goal, v)) return 1;
      for (k = 0; k < NAME_STATE_DIM; ++k) x[k] = x[k] + h * v[k];
    }
    if (!(distance(x, goal, NAME_STATE_DIM) < INFINITY)) break;  /* diverged */
  }
""" + _MAIN_TAIL

_WARP_MAIN = _MAIN_HEAD.replace("LATENT_DECLARATION", "  double y[NAME_STATE_DIM];\n") + r"""  /* Euler steps on the latent coordinates y, where the field is the certified latent field (as cdsp's rollouts). */
  if (NAME_latent(x, goal, y)) return 1;
  for (step = 0; step < steps; ++step) {
    if (distance(x, goal, NAME_STATE_DIM) <= tol) break;
    for (j = 0; j < n_sub; ++j) {
      if (NAME_latent_velocity(y, goal, v)) return 1;
      for (k = 0; k < NAME_STATE_DIM; ++k) y[k] = y[k] + h * v[k];
    }
    if (NAME_state(y, goal, x)) return 1;
    if (!(distance(x, goal, NAME_STATE_DIM) < INFINITY)) break;  /* diverged */
  }
""" + _MAIN_TAIL

_ORIENTATION_MAIN = r"""
int main(int argc, char **argv) {
  double q[4] = NAME_DEFAULT_START_Q, goal_q[4] = NAME_GOAL_Q, omega[3];
  long step, j, n_sub;
  double h, start_time, norm_error, max_norm_error = 0.0;
  int k, converged = 0;
OPTIONS_BLOCK
  if (timed) {
    start_time = seconds();
    for (step = 0; step < timed; ++step) {
      q[1 + step % 3] += 1e-12;
      if (NAME_angular_velocity(q, goal_q, omega)) return 1;
    }
    printf("ns_per_eval=%.6g evaluations=%ld\n", 1e9 * (seconds() - start_time) / (double)timed, timed);
    return 0;
  }
  n_sub = substeps(dt, NAME_EULER_DT_LIMIT);
  if (n_sub < 0) return usage(argv[0], "--dt is too large for this field's explicit-Euler step limit");
  h = dt / (double)n_sub;
  for (step = 0; step < steps; ++step) {
    if (angle(q, goal_q) <= angle_tol) break;
    for (j = 0; j < n_sub; ++j) {
      if (NAME_angular_velocity(q, goal_q, omega)) return 1;
      norm_error = turn(q, omega, h);
      if (!(norm_error <= max_norm_error)) max_norm_error = norm_error;
    }
  }
  converged = angle(q, goal_q) <= angle_tol;
  printf("steps=%ld substeps=%ld final_angle=%.17g max_norm_error=%.3g converged=%d\nq=", step, n_sub,
         angle(q, goal_q), max_norm_error, converged);
  for (k = 0; k < 4; ++k) printf(k ? ",%.17g" : "%.17g", q[k]);
  printf("\n");
  return converged ? 0 : 1;
}
"""

_POSE_MAIN = r"""
int main(int argc, char **argv) {
  double x[3] = NAME_DEFAULT_START, goal[3] = NAME_GOAL, v[3], omega[3];
  double q[4] = NAME_DEFAULT_START_Q, goal_q[4] = NAME_GOAL_Q;
  long step, j, n_position, n_orientation;
  double h_position, h_orientation, start_time, norm_error, max_norm_error = 0.0;
  int k, moving = 1, turning = 1, converged;
OPTIONS_BLOCK
  if (timed) {
    start_time = seconds();
    for (step = 0; step < timed; ++step) {
      x[step % 3] += 1e-12;
      if (NAME_twist(x, q, goal, goal_q, v, omega)) return 1;
    }
    printf("ns_per_eval=%.6g evaluations=%ld\n", 1e9 * (seconds() - start_time) / (double)timed, timed);
    return 0;
  }
  n_position = substeps(dt, NAME_POSITION_EULER_DT_LIMIT);
  n_orientation = substeps(dt, NAME_ORIENTATION_EULER_DT_LIMIT);
  if (n_position < 0 || n_orientation < 0) return usage(argv[0], "--dt is too large for this field's explicit-Euler step limit");
  h_position = dt / (double)n_position;
  h_orientation = dt / (double)n_orientation;
  /* One clock; each part stops once within its tolerance (as cdsp's pose rollouts do). */
  for (step = 0; step < steps && (moving || turning); ++step) {
    moving = moving && distance(x, goal, 3) > tol;
    turning = turning && angle(q, goal_q) > angle_tol;
    for (j = 0; moving && j < n_position; ++j) {
      if (NAME_position_velocity(x, goal, v)) return 1;
      for (k = 0; k < 3; ++k) x[k] = x[k] + h_position * v[k];
    }
    for (j = 0; turning && j < n_orientation; ++j) {
      if (NAME_orientation_angular_velocity(q, goal_q, omega)) return 1;
      norm_error = turn(q, omega, h_orientation);
      if (!(norm_error <= max_norm_error)) max_norm_error = norm_error;
    }
  }
  converged = distance(x, goal, 3) <= tol && angle(q, goal_q) <= angle_tol;
  printf("steps=%ld final_distance=%.17g final_angle=%.17g max_norm_error=%.3g converged=%d\nx=", step,
         distance(x, goal, 3), angle(q, goal_q), max_norm_error, converged);
  for (k = 0; k < 3; ++k) printf(k ? ",%.17g" : "%.17g", x[k]);
  printf("\nq=");
  for (k = 0; k < 4; ++k) printf(k ? ",%.17g" : "%.17g", q[k]);
  printf("\n");
  return converged ? 0 : 1;
}
"""


def program(name: str, kind: str, dim: int = 3) -> str:
    """The C source of ``NAME_rollout.c`` for a primitive kind (position, position-sd, position-warp, orientation, pose)
    of ``dim`` positions."""
    options = []
    if kind in ("position", "position-sd", "position-warp", "pose"):
        options += [_option("start", "x", dim), _option("goal", "goal", dim)]
    if kind in ("orientation", "pose"):
        options += [_option("start-q", "q", 4, quaternion=True), _option("goal-q", "goal_q", 4, quaternion=True)]
    main = {"position": _POSITION_MAIN, "position-sd": _POSITION_MAIN, "position-warp": _WARP_MAIN,
            "orientation": _ORIENTATION_MAIN, "pose": _POSE_MAIN}[kind]  # fmt: skip
    block = _OPTIONS.replace("OPTIONS\n", "\n".join(options) + "\n")
    helpers = _COMMON + (_DISTANCE if kind != "orientation" else "") + (_QUATERNION if kind in ("orientation", "pose") else "")
    doc = (f"/* {name}_rollout.c: roll the exported field out and print the final distance to the goal (generated by cdsp).\n"
           " * Build: make (see the Makefile), or cc -O3 -o NAME_rollout NAME_rollout.c NAME.c NAME_casadi.c -lm\n"
           " * Run:   ./NAME_rollout [--dt S] [--steps N] [--tol T] [--angle-tol A] [--start ..] [--goal ..] "
           "[--start-q ..] [--goal-q ..] [--time N]\n"
           " * Each step of dt takes ceil(dt / limit) explicit-Euler sub-steps (limit: the field's step limit in NAME.h),\n"
           " * the rule of cdsp's rollouts; orientations move by the exponential map and are renormalised. */\n")  # fmt: skip
    return (doc + helpers + main.replace("OPTIONS_BLOCK", block)).replace("NAME", name)


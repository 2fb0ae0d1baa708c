"""The inverse of a ``cdsp-warp`` model's warp as hand-written C: ``NAME_state``, the state of latent coordinates.

``x = goal + L phi^-1((y - goal) / L + phi(0))``, the warp's steps undone last first; step ``i``
moves back along ``v_i`` by the root ``s`` in [0, 1] of ``s = exp(-|z - s v_i - c_i|^2 / rho_i^2)``,
found by the safeguarded Newton iteration of :func:`cdsp.data.warp._step_amount` (a Newton step
that leaves the bracket is replaced by bisection), stopped when it changes by at most 4e-16, at
most 60 iterations: the same arithmetic, state by state, as NumPy's path of
:meth:`cdsp.data.warp.GaussianWarp.inverse`.

A loop that stops when converged is what the iteration needs: a step whose margin is small, or
whose translations overlap others', may take ten or more iterations, and a fixed number of
iterations unrolled into an expression is either too few somewhere or too long to compile.
"""

from __future__ import annotations

import numpy as np

from cdsp.export.description import number, numbers
from cdsp.export.entry_points import CCode

#: As :func:`cdsp.data.warp._step_amount`: at most this many iterations, stopped at this change.
MAX_ITERATIONS = 60
CONVERGED = 4e-16

_SOURCE = r"""
/* @NAME@_cs_@ENTRY@: the state of latent coordinates, x = goal + L phi^-1((y - goal) / L + phi(0)) (written by
 * cdsp.export.warp_inverse, not by CasADi): the warp's @M@ steps undone last first, each by a safeguarded
 * Newton iteration on its amount s in [0, 1] (cdsp.data.warp._step_amount). */
static const double @NAME@_@ENTRY@_centres[@M1@][@D@] = @CENTRES@;
static const double @NAME@_@ENTRY@_vectors[@M1@][@D@] = @VECTORS@;
static const double @NAME@_@ENTRY@_rho2[@M1@] = @RHO2@;            /* rho_i^2 */
static const double @NAME@_@ENTRY@_two_over_rho2[@M1@] = @TWO@;    /* 2 / rho_i^2 */
static const double @NAME@_@ENTRY@_vv[@M1@] = @VV@;                /* v_i . v_i */
static const double @NAME@_@ENTRY@_origin[@D@] = @ORIGIN@;         /* phi(0) */

int @NAME@_cs_@ENTRY@(const casadi_real** arg, casadi_real** res, casadi_int* iw, casadi_real* w, int mem) {
  enum { d = @D@, m = @M@ };
  double z[d];
  int i, step, iteration;
  (void)iw; (void)w; (void)mem;
  if (!arg[0] || !arg[1]) return 1;
  for (i = 0; i < d; ++i) z[i] = (arg[0][i] - arg[1][i]) / @LENGTH@ + @NAME@_@ENTRY@_origin[i];
  for (step = m - 1; step >= 0; --step) {
    const double *c = @NAME@_@ENTRY@_centres[step], *v = @NAME@_@ENTRY@_vectors[step];
    const double rho2 = @NAME@_@ENTRY@_rho2[step], vv = @NAME@_@ENTRY@_vv[step];
    double a, av = 0.0, aa = 0.0, low = 0.0, high = 1.0, s, k, g, newton, next;
    for (i = 0; i < d; ++i) {
      a = z[i] - c[i];
      av += a * v[i];
      aa += a * a;
    }
    s = exp(-aa / rho2);  /* the amount at z itself: a good start */
    for (iteration = 0; iteration < @MAX_ITERATIONS@; ++iteration) {
      k = exp(-(aa - 2.0 * s * av + s * s * vv) / rho2);
      g = s - k;
      if (g < 0) low = s;
      if (g >= 0) high = s;
      newton = s - g / (1.0 + k * @NAME@_@ENTRY@_two_over_rho2[step] * (s * vv - av));
      next = (newton >= low && newton <= high) ? newton : 0.5 * (low + high);
      if (fabs(next - s) <= @CONVERGED@) {
        s = next;
        break;
      }
      s = next;
    }
    for (i = 0; i < d; ++i) z[i] = z[i] - s * v[i];
  }
  if (res[0]) for (i = 0; i < d; ++i) res[0][i] = arg[1][i] + @LENGTH@ * z[i];
  return 0;
}
"""

_HEADER = """\
/* @NAME@_cs_@ENTRY@: the state of latent coordinates (cdsp.export.warp_inverse), in CasADi's calling convention. */
int @NAME@_cs_@ENTRY@(const casadi_real** arg, casadi_real** res, casadi_int* iw, casadi_real* w, int mem);
#define @NAME@_cs_@ENTRY@_SZ_ARG 2
#define @NAME@_cs_@ENTRY@_SZ_RES 1
#define @NAME@_cs_@ENTRY@_SZ_IW 0
#define @NAME@_cs_@ENTRY@_SZ_W 0"""


def inverse_code(field, entry: str) -> CCode:
    """The C of ``NAME_<entry>`` (inputs y, goal; output x) for a :class:`~cdsp.primitives.warped.WarpedPrimitive`."""
    warp = field.warp
    m, d = warp.n_steps, warp.dim
    padded = max(m, 1)  # C has no empty arrays: an identity warp keeps one unused row

    def rows(values: np.ndarray) -> str:
        return numbers(values if m else np.zeros((1, d)))

    def vector(values: list[float]) -> str:
        return "{" + ", ".join(number(v) for v in (values if m else [1.0])) + "}"

    radii = [float(rho) for rho in warp.radii]
    values = {
        "@ENTRY@": entry, "@M@": str(m), "@M1@": str(padded), "@D@": str(d),
        "@CENTRES@": rows(warp.centres), "@VECTORS@": rows(warp.vectors),
        "@RHO2@": vector([rho**2 for rho in radii]), "@TWO@": vector([2.0 / rho**2 for rho in radii]),
        "@VV@": vector([float(v @ v) for v in warp.vectors]),
        "@ORIGIN@": numbers(np.asarray(field._chart.origin, dtype=np.float64)),
        "@LENGTH@": number(field.length_scale), "@MAX_ITERATIONS@": str(MAX_ITERATIONS), "@CONVERGED@": number(CONVERGED),
    }  # fmt: skip
    source, header = _SOURCE, _HEADER
    for key, value in values.items():
        source, header = source.replace(key, value), header.replace(key, value)
    return CCode(declarations=header, definitions=source)

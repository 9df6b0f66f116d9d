/* Evaluate tau, tau', tau'' of the Franka Panda with the C code exported by pga-casadi.
 *
 * Build (see Makefile, or docs/export-to-c.md):
 *   pga-casadi export --robot panda --order 2 --out build --no-compile
 *   cc -std=c99 -Wall -Wextra -Werror -O2 -Ibuild main.c build/panda_inverse_dynamics.c -lm -o main
 *   ./main [t]
 *
 * The state is the test motion of Gaz et al. (RA-L 2019) used by Mueller (RA-L 2021) and the
 * PGA paper: q_i(t) = A_i cos(w_i t), with its first four time derivatives in closed form,
 * at t = 0.5 s unless given on the command line.
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>

#include "panda_inverse_dynamics.h"

#define N 7

static void print_vector(const char* label, const casadi_real* x) {
  int i;
  printf("%s", label);
  for (i = 0; i < N; ++i) printf(" %.17g", x[i]);
  printf("\n");
}

int main(int argc, char* argv[]) {
  /* Amplitudes (rad) and frequencies (rad/s): Gaz et al. 2019, Table I. */
  static const double A[N] = {-1.2944, 0.7175, -0.5691, 0.5849, 1.6216, -0.9188, 0.4218};
  static const double w[N] = {1.7074, 3.0800, 2.1085, 3.5904, 1.4183, 2.2856, 5.9275};
  double t = argc > 1 ? atof(argv[1]) : 0.5;
  casadi_real q[N], dq[N], ddq[N], d3q[N], d4q[N], tau[N], dtau[N], ddtau[N];
  /* Inputs and outputs by pointer, work arrays on the stack: no allocation, reentrant. */
  const casadi_real* arg[panda_inverse_dynamics_SZ_ARG];
  casadi_real* res[panda_inverse_dynamics_SZ_RES];
  casadi_int iw[panda_inverse_dynamics_SZ_IW + 1]; /* + 1: C has no arrays of length 0 */
  casadi_real work[panda_inverse_dynamics_SZ_W + 1];
  int i;

  for (i = 0; i < N; ++i) {
    double c = cos(w[i] * t), s = sin(w[i] * t);
    q[i] = A[i] * c;
    dq[i] = -A[i] * w[i] * s;
    ddq[i] = -A[i] * w[i] * w[i] * c;
    d3q[i] = A[i] * w[i] * w[i] * w[i] * s;
    d4q[i] = A[i] * w[i] * w[i] * w[i] * w[i] * c;
  }
  arg[0] = q; arg[1] = dq; arg[2] = ddq; arg[3] = d3q; arg[4] = d4q;
  res[0] = tau; res[1] = dtau; res[2] = ddtau;
  if (panda_inverse_dynamics(arg, res, iw, work, 0) != 0) {
    fprintf(stderr, "panda_inverse_dynamics failed\n");
    return 1;
  }
  printf("t %.17g\n", t);
  print_vector("q", q);
  print_vector("dq", dq);
  print_vector("ddq", ddq);
  print_vector("d3q", d3q);
  print_vector("d4q", d4q);
  print_vector("tau", tau);
  print_vector("dtau", dtau);
  print_vector("ddtau", ddtau);
  return 0;
}

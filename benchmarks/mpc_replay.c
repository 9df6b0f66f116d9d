/* Replay recorded closed-loop inputs through the exported MPC and time every call.
 * Build: cc -std=c99 ... -DMPC_HEADER='"panda_mpc.h"' -DPREFIX=panda_mpc -DUPREFIX=PANDA_MPC mpc_replay.c panda_mpc.c -lm
 *        (-DMPC_CALLGRIND: under valgrind --tool=callgrind, one dump per step, instruction counts)
 * Run:   mpc_replay in.bin out.bin calls runs clock
 *        clock 1: the controller gets clock_gettime(CLOCK_MONOTONIC) as the clock of its step
 *        time budget (MPCOptions.step_budget_seconds); 0: no clock, no time budget.
 * in.bin: per call (one inner period) a flag (1: step, 0: torque), the time since the step,
 *         the measurement (2n doubles) and the reference window ((N+1) n doubles, used by step).
 * out.bin: per run and call: seconds, QP iterations (steps), status (steps), QP flag (steps),
 *          u (n doubles). */
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include MPC_HEADER
#ifdef MPC_CALLGRIND
#include <valgrind/callgrind.h>
#endif

#define CAT2(a, b) a##b
#define CAT(a, b) CAT2(a, b)
#define FN(x) CAT(PREFIX, x)
#define MEM CAT(PREFIX, _memory)
#define NJ CAT(UPREFIX, _NJ)
#define NREC_OUT (4 + NJ)

static MEM mem;

static double monotonic(void* context) {
  struct timespec t;
  (void) context;
  clock_gettime(CLOCK_MONOTONIC, &t);
  return (double) t.tv_sec + 1e-9 * (double) t.tv_nsec;
}

int main(int argc, char** argv) {
  FILE *fi, *fo;
  long calls, runs, k, r;
  int use_clock;
  const long ny = 2 * NJ, nrec = 2 + 2 * NJ + CAT(UPREFIX, _NREF);
  double *in, u[NJ], rec[NREC_OUT];
  struct timespec t0, t1;
  if (argc != 6) return 2;
  calls = atol(argv[3]);
  runs = atol(argv[4]);
  use_clock = atoi(argv[5]);
  in = (double*) malloc(sizeof(double) * (size_t) (calls * nrec));
  fi = fopen(argv[1], "rb");
  if (!fi || !in) return 3;
  if (fread(in, sizeof(double), (size_t) (calls * nrec), fi) != (size_t) (calls * nrec)) return 4;
  fclose(fi);
  fo = fopen(argv[2], "wb");
  if (!fo) return 5;
  for (r = 0; r < runs; ++r) {
    FN(_init)(&mem);
    if (use_clock) FN(_set_clock)(&mem, monotonic, 0);
    for (k = 0; k < calls; ++k) {
      const double* c = in + k * nrec;
      const double* y = c + 2;
      int i, status = 0;
      clock_gettime(CLOCK_MONOTONIC, &t0);
      if (c[0] != 0.0) {
#ifdef MPC_CALLGRIND
        CALLGRIND_ZERO_STATS;
#endif
        status = FN(_step)(&mem, y, y + ny, u);
#ifdef MPC_CALLGRIND
        CALLGRIND_DUMP_STATS;
#endif
      } else {
        FN(_torque)(&mem, y, c[1], u);
      }
      clock_gettime(CLOCK_MONOTONIC, &t1);
      rec[0] = (double) (t1.tv_sec - t0.tv_sec) + 1e-9 * (double) (t1.tv_nsec - t0.tv_nsec);
      rec[1] = c[0] != 0.0 ? (double) FN(_qp_iterations)(&mem) : 0.0;
      rec[2] = (double) status;
      rec[3] = c[0] != 0.0 ? (double) FN(_qp_flag)(&mem) : 0.0;
      for (i = 0; i < NJ; ++i) rec[4 + i] = u[i];
      fwrite(rec, sizeof(double), NREC_OUT, fo);
    }
  }
  fclose(fo);
  free(in);
  return 0;
}

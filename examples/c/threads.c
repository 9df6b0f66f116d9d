/* Call the exported Panda inverse dynamics from several threads at once and check that every
 * thread gets, bit for bit, the result of a single-threaded call (the generated code holds no
 * global mutable state; each thread owns its arg, res, iw, w).
 *
 *   cc -std=c99 -O2 -pthread -Ibuild threads.c build/panda_inverse_dynamics.c -lm -o threads
 *   ./threads [threads] [calls per thread]     -> prints "ok" and exits 0, or exits 1
 */
#define _POSIX_C_SOURCE 200112L
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "panda_inverse_dynamics.h"

#define N 7
#define MAX_THREADS 16
#define STATES 4

static casadi_real inputs[STATES][5][N];
static casadi_real expected[STATES][3][N];

static int evaluate(int state, casadi_real out[3][N]) {
  const casadi_real* arg[panda_inverse_dynamics_SZ_ARG];
  casadi_real* res[panda_inverse_dynamics_SZ_RES];
  casadi_int iw[panda_inverse_dynamics_SZ_IW + 1];
  casadi_real w[panda_inverse_dynamics_SZ_W + 1];
  int k;
  for (k = 0; k < 5; ++k) arg[k] = inputs[state][k];
  for (k = 0; k < 3; ++k) res[k] = out[k];
  return panda_inverse_dynamics(arg, res, iw, w, 0);
}

typedef struct { int id; long calls; long mismatches; } job_t;

static void* run(void* data) {
  job_t* job = (job_t*)data;
  casadi_real out[3][N];
  long c;
  for (c = 0; c < job->calls; ++c) {
    int state = (int)((c + job->id) % STATES); /* threads work on different states at once */
    if (evaluate(state, out) != 0 || memcmp(out, expected[state], sizeof(out)) != 0) {
      job->mismatches++;
    }
  }
  return NULL;
}

int main(int argc, char* argv[]) {
  int threads = argc > 1 ? atoi(argv[1]) : 4;
  long calls = argc > 2 ? atol(argv[2]) : 20000;
  pthread_t tid[MAX_THREADS];
  job_t jobs[MAX_THREADS];
  long mismatches = 0;
  int s, k, i;
  if (threads < 1 || threads > MAX_THREADS) {
    fprintf(stderr, "threads must be 1..%d\n", MAX_THREADS);
    return 2;
  }
  for (s = 0; s < STATES; ++s) {
    for (k = 0; k < 5; ++k) {
      for (i = 0; i < N; ++i) inputs[s][k][i] = 0.3 * (s + 1) * ((i + 2 * k) % 5 - 2) + 0.1 * k;
    }
    if (evaluate(s, expected[s]) != 0) return 1;
  }
  for (i = 0; i < threads; ++i) {
    jobs[i].id = i; jobs[i].calls = calls; jobs[i].mismatches = 0;
    if (pthread_create(&tid[i], NULL, run, &jobs[i]) != 0) return 1;
  }
  for (i = 0; i < threads; ++i) {
    pthread_join(tid[i], NULL);
    mismatches += jobs[i].mismatches;
  }
  if (mismatches) {
    printf("%ld mismatches\n", mismatches);
    return 1;
  }
  printf("ok %d threads x %ld calls\n", threads, calls);
  return 0;
}

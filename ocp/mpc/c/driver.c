/* ---- driver: input checks, the sequence of generated functions, fallback (ocp/mpc/c/driver.c).
 * The Python controller ocp.mpc.MPCController (step, torque) is the same sequence, statement by
 * statement: the state estimate of one inner period, its prediction over the input delay, then
 * the QP (step) or the inner-loop torque (torque). */

/* the QP's constants: H^-1 = J0 J0^T (column-major), the sparsity of the rows (the columns of
 * A^T in compressed-column form) and the slack variable of each row (-1: a hard row) */
static const double @NAME@_hessian_inverse_factor[@NVAR@ * @NVAR@] = {@J0@};
static const int @NAME@_at_colind[@NCON@ + 1] = {@ATCOLIND@};
static const int @NAME@_at_row[@NNZA@] = {@ATROW@};
static const int @NAME@_row_slack[@NCON@] = {@ROWSLACK@};
/* warm start: row i of a QP is row row_shift[i] of the previous sample's QP (the same constraint
 * one stage later; -1: none), ocp.mpc.TrackingMPC.row_shift */
static const int @NAME@_row_shift[@NCON@] = {@ROWSHIFT@};
static const int @NAME@_qp_warm_start = @QPWARM@;
/* time budget of one step [s] on the user's clock (INFINITY: none), MPCOptions.step_budget_seconds:
 * the QP stops when the step has run this long */
static const double @NAME@_step_time_budget = @STEPTIMEBUDGET@;
static const double @NAME@_q_lower[@NJ@] = {@QLO@};
static const double @NAME@_q_upper[@NJ@] = {@QHI@};
static const double @NAME@_u_max[@NJ@] = {@UMAX@};
/* innovation monitor (MPCOptions.envelope_limit, envelope_time_constant): the bounds (link, motor; 0:
 * none) on the moving mean of each encoder's squared innovation over its predicted variance,
 * and the weight of a new period in it (inner period / envelope_time_constant) */
static const double @NAME@_envelope_limit[2] = {@ENVLIMIT@};
static const double @NAME@_envelope_alpha = @ENVALPHA@;

static int @NAME@_finite(const double* x, int n) {
  int i;
  for (i = 0; i < n; ++i) {
    if (!isfinite(x[i])) return 0;
  }
  return 1;
}

static void @NAME@_vcopy(double* to, const double* from, int n) {
  int i;
  for (i = 0; i < n; ++i) to[i] = from[i];
}

/* xe_next = one RK4 step of the estimator's mean from xe under the torque u */
static int @NAME@_predict(@NAME@_memory* m, const double* xe, const double* u, double* xe_next) {
  m->arg[0] = xe;
  m->arg[1] = u;@PAYLOAD_ARG2@
  m->res[0] = xe_next;
  return @NAME@_mpc_predict(m->arg, m->res, m->iw, m->w, 0);
}

/* One inner period of the extended Kalman filter and the prediction of its mean over the input
 * delay into m->xp, with what the MPC plans from (m->y4, m->d) (ocp.mpc.estimator): predict
 * with the torque that acted over the last period, correct with y when it is finite. Returns 1
 * when m->xp holds an estimate (0 before the first finite y). */
static int @NAME@_estimate(@NAME@_memory* m, const double* y, int finite) {
  const int n = @NJ@;
  int k, flag;
  if (!m->have_xe) {
    if (!finite) return 0;
    m->arg[0] = y;@PAYLOAD_ARG1@
    m->res[0] = m->s;
    m->res[1] = m->u_init;
    if (@NAME@_mpc_estimator_init(m->arg, m->res, m->iw, m->w, 0) != 0) return 0;
    for (k = 0; k < @DELAY@; ++k) @NAME@_vcopy(m->pipe + k * n, m->u_init, n);
    m->n_pipe = @DELAY@;
    m->have_xe = 1;
  } else {
@IF_PAYLOAD@    /* the payload is propagate's argument 2 and filter's 3, after y */
    m->arg[0] = m->s;
    m->arg[1] = m->pipe;@PAYLOAD_ARG2@
    m->res[0] = m->stmp;
    if (finite) {
      m->arg[2] = y;@PAYLOAD_ARG3@
      m->res[1] = m->innovation;
      flag = @NAME@_mpc_estimator_filter(m->arg, m->res, m->iw, m->w, 0);
      if (flag == 0 && @NAME@_finite(m->innovation, 2 * n)) {
        for (k = 0; k < 2 * n; ++k) {
          m->monitor[k] += @NAME@_envelope_alpha * (m->innovation[k] - m->monitor[k]);
        }
      }
    } else {
      flag = @NAME@_mpc_estimator_propagate(m->arg, m->res, m->iw, m->w, 0);
    }
    if (flag == 0) @NAME@_vcopy(m->s, m->stmp, 35 * n);
    for (k = 0; k + 1 < m->n_pipe; ++k) @NAME@_vcopy(m->pipe + k * n, m->pipe + (k + 1) * n, n);
    m->n_pipe -= 1;
  }
  @NAME@_vcopy(m->xp, m->s, 7 * n);
  for (k = 0; k < m->n_pipe; ++k) {
    if (@NAME@_predict(m, m->xp, m->pipe + k * n, m->xtmp) == 0) @NAME@_vcopy(m->xp, m->xtmp, 7 * n);
  }
  m->arg[0] = m->xp;
  m->res[0] = m->y4;
  m->res[1] = m->dtmp;
  if (@NAME@_mpc_estimate_model(m->arg, m->res, m->iw, m->w, 0) == 0
      && @NAME@_finite(m->dtmp, 2 * n)) {
    @NAME@_vcopy(m->d, m->dtmp, 2 * n);
  }
  return 1;
}

/* Flat state (q, dq, ddq, d3q) of the estimate's (q, dq, theta_s, dtheta_s) m->y4 into m->xhat,
 * with its link-side disturbance; returns the generated function's flag. */
static int @NAME@_flat_state(@NAME@_memory* m) {
  const int n = @NJ@;
  m->arg[0] = m->y4;
  m->arg[1] = m->y4 + n;
  m->arg[2] = m->y4 + 2 * n;
  m->arg[3] = m->y4 + 3 * n;
  m->arg[4] = m->d;@PAYLOAD_ARG5@
  m->res[0] = m->xhat;
  return @NAME@_mpc_flat_state(m->arg, m->res, m->iw, m->w, 0);
}

int @NAME@_init(@NAME@_memory* m) {
  int i;
  /* the work memory in @NAME@_memory is sized by ocp.mpc.dualqp_work_sizes */
  if (dualqp_work_size(@NVAR@, @NCON@) > @QPSZW@ || dualqp_iwork_size(@NVAR@, @NCON@) > @QPSZIW@) {
    return -1;
  }
  for (i = 0; i < @NH@ * @NJ@; ++i) m->vbar[i] = 0.0;
  for (i = 0; i < @NJ@; ++i) m->q_last[i] = 0.0;
  for (i = 0; i < 2 * @NJ@; ++i) m->d[i] = 0.0;
  for (i = 0; i < 2 * @NJ@; ++i) m->monitor[i] = 0.0;
  m->have_q = 0;
  m->have_plan = 0;
  m->have_xe = 0;
  m->n_pipe = 0;
@IF_PAYLOAD@  for (i = 0; i < 10; ++i) m->payload[i] = 0.0;
  m->status = @UNAME@_OK;
  m->qp_iterations = 0;
  m->qp_flag = 0;
  m->have_lam = 0;
  m->clock = 0;
  m->clock_context = 0;
  m->step_t0 = 0.0;
  return 0;
}

void @NAME@_set_clock(@NAME@_memory* m, double (*clock)(void*), void* context) {
  m->clock = clock;
  m->clock_context = context;
}

/* dualqp's stop callback: the step has run longer than its time budget on the user's clock */
static int @NAME@_qp_stop(void* context) {
  @NAME@_memory* m = (@NAME@_memory*) context;
  return m->clock(m->clock_context) - m->step_t0 > @NAME@_step_time_budget;
}

/* u = clip(g(q) + d_l + d_m - D_fb dtheta); dtheta = NULL means 0 */
static void @NAME@_fallback_torque(@NAME@_memory* m, const double* q, const double* dtheta,
                                   double* u) {
  static const double zero[@NJ@] = {0};
  m->arg[0] = q;
  m->arg[1] = dtheta ? dtheta : zero;
  m->arg[2] = m->d;@PAYLOAD_ARG3@
  m->res[0] = u;
  if (@NAME@_mpc_fallback(m->arg, m->res, m->iw, m->w, 0) != 0 || !@NAME@_finite(u, @NJ@)) {
    int i;
    for (i = 0; i < @NJ@; ++i) u[i] = 0.0;
  }
}

/* the measurement is unusable: the gravity torque at the last valid q, 0 if there is none */
static void @NAME@_bad_measurement_torque(@NAME@_memory* m) {
  int i;
  if (m->have_q) {
    @NAME@_fallback_torque(m, m->q_last, 0, m->u);
  } else {
    for (i = 0; i < @NJ@; ++i) m->u[i] = 0.0;
  }
}

/* u = m->u clipped to |u| <= u_max, and sent: appended to the torques not yet acting */
static void @NAME@_send(@NAME@_memory* m, double* u) {
  int i;
  for (i = 0; i < @NJ@; ++i) {
    double v = m->u[i];
    if (v > @NAME@_u_max[i]) v = @NAME@_u_max[i];
    if (v < -@NAME@_u_max[i]) v = -@NAME@_u_max[i];
    u[i] = v;
  }
  if (m->have_xe && m->n_pipe < @DELAY@ + 1) {
    @NAME@_vcopy(m->pipe + m->n_pipe * @NJ@, u, @NJ@);
    m->n_pipe += 1;
  }
}

/* the innovation monitor is above its bound on some joint */
static int @NAME@_beyond_envelope(const @NAME@_memory* m) {
  int i;
  for (i = 0; i < 2 * @NJ@; ++i) {
    const double limit = @NAME@_envelope_limit[i < @NJ@ ? 0 : 1];
    if (limit > 0.0 && m->monitor[i] > limit) return 1;
  }
  return 0;
}

static int @NAME@_finish(@NAME@_memory* m, int status, double* u) {
  if (status != @UNAME@_OK && status != @UNAME@_REFERENCE_CLIPPED && status != @UNAME@_QP_BUDGET
      && status != @UNAME@_BEYOND_ENVELOPE) {
    m->have_plan = 0;
  }
  @NAME@_send(m, u);
  m->status = status;
  return status;
}

int @NAME@_step(@NAME@_memory* m, const double* y, const double* q_ref, double* u) {
  const int n = @NJ@;
  int i, clipped = 0, flag, status;
  const int finite = @NAME@_finite(y, 2 * n);
  const int warm = @NAME@_qp_warm_start && m->have_lam;
  if (m->clock != 0) m->step_t0 = m->clock(m->clock_context);
  m->qp_iterations = 0;
  m->qp_flag = 0;
  m->have_lam = 0; /* set again only by an optimal QP of this step */
  /* 1. measurement -> state estimate, predicted over the delay -> flat state */
  @NAME@_estimate(m, y, finite);
  if (!finite) {
    @NAME@_bad_measurement_torque(m);
    return @NAME@_finish(m, @UNAME@_BAD_MEASUREMENT, u);
  }
  for (i = 0; i < n; ++i) m->q_last[i] = y[i];
  m->have_q = 1;
  flag = @NAME@_flat_state(m);
  if (flag != 0 || !@NAME@_finite(m->xhat, 4 * n)) {
    @NAME@_fallback_torque(m, y, 0, m->u);
    return @NAME@_finish(m, @UNAME@_BAD_MEASUREMENT, u);
  }
  /* 2. reference window: finite, clipped into the joint range */
  if (!@NAME@_finite(q_ref, (@NH@ + 1) * n)) {
    @NAME@_fallback_torque(m, y, m->xp + 3 * n, m->u);
    return @NAME@_finish(m, @UNAME@_BAD_REFERENCE, u);
  }
  for (i = 0; i < (@NH@ + 1) * n; ++i) {
    double v = q_ref[i];
    const int j = i % n;
    if (v < @NAME@_q_lower[j]) { v = @NAME@_q_lower[j]; clipped = 1; }
    if (v > @NAME@_q_upper[j]) { v = @NAME@_q_upper[j]; clipped = 1; }
    m->qref[i] = v;
  }
  status = clipped ? @UNAME@_REFERENCE_CLIPPED : @UNAME@_OK;
  if (@NAME@_beyond_envelope(m)) status = @UNAME@_BEYOND_ENVELOPE;
  /* 3. condensed QP data at the shifted guess, rolled out from the estimated flat state */
  m->arg[0] = m->xhat;
  m->arg[1] = m->vbar;
  m->arg[2] = m->qref;
  m->arg[3] = m->d;@PAYLOAD_ARG4@
  m->res[0] = m->g;
  m->res[1] = m->at;
  m->res[2] = m->lo;
  m->res[3] = m->hi;
  flag = @NAME@_mpc_qp_data(m->arg, m->res, m->iw, m->w, 0);
  /* 4. one QP: the dual active-set solver with the constant inverse Hessian factor, warm
   * started from the last optimal QP's active set shifted by one stage (the sides it adds
   * first while they are violated; the optimum is the same), stopped by the iteration budget
   * or the step's time budget on the user's clock */
  if (flag == 0) {
    const int timed = m->clock != 0 && isfinite(@NAME@_step_time_budget);
    for (i = 0; i < @NCON@; ++i) {
      const int j = @NAME@_row_shift[i];
      const double l = warm && j >= 0 ? m->lam[j] : 0.0;
      m->qp_prio[i] = l > 0.0 ? 1 : (l < 0.0 ? -1 : 0);
    }
    flag = dualqp_solve(@NVAR@, @NCON@, @NAME@_hessian_inverse_factor, m->g, @NAME@_at_colind,
                        @NAME@_at_row, m->at, m->lo, m->hi, @NAME@_row_slack, @QPMAXITER@,
                        @QPTOL@, warm ? m->qp_prio : 0, timed ? @NAME@_qp_stop : 0, m, m->dz,
                        m->lam, &m->qp_iterations, &m->cost, m->qp_w, m->qp_iw);
    m->qp_flag = flag;
  }
  if (flag != 0 || !@NAME@_finite(m->dz, @NVAR@)) {
    /* a budget is spent (or no usable step): the previous plan, shifted */
    for (i = 0; i < @NVAR@; ++i) m->dz[i] = 0.0;
    status = @UNAME@_QP_BUDGET;
  }
  /* 5. torque of the new plan at the estimated state; shift the plan */
  m->arg[0] = m->xhat;
  m->arg[1] = m->vbar;
  m->arg[2] = m->dz;
  m->arg[3] = m->d;@PAYLOAD_ARG4@
  m->res[0] = m->u;
  m->res[1] = m->vbar_new;
  m->res[2] = m->v0;
  flag = @NAME@_mpc_update(m->arg, m->res, m->iw, m->w, 0);
  if (flag != 0 || !@NAME@_finite(m->u, n)) {
    for (i = 0; i < @NH@ * n; ++i) m->vbar[i] = 0.0;
    @NAME@_fallback_torque(m, y, m->xp + 3 * n, m->u);
    return @NAME@_finish(m, @UNAME@_QP_FAILED, u);
  }
  m->have_plan = 1;
  m->have_lam = status != @UNAME@_QP_BUDGET;
  for (i = 0; i < @NH@ * n; ++i) m->vbar[i] = m->vbar_new[i];
  for (i = 0; i < 4 * n; ++i) m->x0[i] = m->xhat[i];
  return @NAME@_finish(m, status, u);
}

void @NAME@_torque(@NAME@_memory* m, const double* y, double t, double* u) {
  const int n = @NJ@;
  const int finite = @NAME@_finite(y, 2 * n);
  int ok = 0;
  @NAME@_estimate(m, y, finite);
  if (!finite) {
    @NAME@_bad_measurement_torque(m);
  } else if (!m->have_plan || !isfinite(t)) {
    @NAME@_fallback_torque(m, y, m->xp + 3 * n, m->u);
  } else {
    if (@NAME@_flat_state(m) == 0) {
      m->arg[0] = m->xhat;
      m->arg[1] = m->x0;
      m->arg[2] = m->v0;
      m->arg[3] = &t;
      m->arg[4] = m->d;@PAYLOAD_ARG5@
      m->res[0] = m->u;
      ok = @NAME@_mpc_torque(m->arg, m->res, m->iw, m->w, 0) == 0 && @NAME@_finite(m->u, n);
    }
    if (!ok) @NAME@_fallback_torque(m, y, m->xp + 3 * n, m->u);
  }
  @NAME@_send(m, u);
}

int @NAME@_status(const @NAME@_memory* m) { return m->status; }
@IF_PAYLOAD@
@IF_PAYLOAD@int @NAME@_set_payload(@NAME@_memory* m, const double payload[10]) {
@IF_PAYLOAD@  int i;
@IF_PAYLOAD@  if (!@NAME@_finite(payload, 10) || payload[0] < 0.0) return -1;
@IF_PAYLOAD@  for (i = 0; i < 10; ++i) m->payload[i] = payload[i];
@IF_PAYLOAD@  return 0;
@IF_PAYLOAD@}

void @NAME@_innovation_monitor(const @NAME@_memory* m, double* out) {
  int i;
  for (i = 0; i < 2 * @NJ@; ++i) out[i] = m->monitor[i];
}

void @NAME@_estimate_state(const @NAME@_memory* m, double* out) {
  int i;
  for (i = 0; i < 7 * @NJ@; ++i) out[i] = m->have_xe ? m->xp[i] : NAN;
}

void @NAME@_dimensions(int* out) {
  out[0] = @NJ@;
  out[1] = @NH@;
  out[2] = @NSUB@;
  out[3] = @DELAY@;
}

double @NAME@_sample_time(void) { return @DT@; }

int @NAME@_qp_iterations(const @NAME@_memory* m) { return m->qp_iterations; }

int @NAME@_qp_flag(const @NAME@_memory* m) { return m->qp_flag; }

const char* @NAME@_status_string(int status) {
  switch (status) {
    case @UNAME@_OK: return "ok";
    case @UNAME@_REFERENCE_CLIPPED: return "reference clipped into the joint limits";
    case @UNAME@_BAD_MEASUREMENT: return "bad measurement (NaN/Inf): gravity torque at last valid q";
    case @UNAME@_BAD_REFERENCE: return "bad reference (NaN/Inf): gravity compensation with damping";
    case @UNAME@_QP_FAILED: return "plan torque not finite: gravity compensation with damping";
    case @UNAME@_QP_BUDGET: return "QP budget spent: the previous plan, shifted";
    case @UNAME@_BEYOND_ENVELOPE:
      return "beyond the envelope: the encoders disagree with the filter's noise and model";
    default: return "unknown status";
  }
}

unsigned long @NAME@_memory_size(void) { return (unsigned long) sizeof(@NAME@_memory); }

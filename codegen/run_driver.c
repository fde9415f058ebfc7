/* nlgshimmy run driver: one whole simulation of a generated model per call.
 *
 * Compiled into every model library beside the CasADi-generated functions it calls
 * directly: q (p) -> the parameter-only terms of the right-hand side, f_q (x, q) -> x_dot
 * (f with those terms precomputed: once per run, or per stage under an input schedule),
 * f_x (x, p) -> df/dx (column-major), out (x, p) -> y and sw (x, p, v) -> [s, w, ds/dx v] (the model's switching outputs, their layer widths and
 * their rates along v). Nothing here knows about friction or gears: the model declares
 * what switches.
 *
 * Integrators: Dormand-Prince 5(4) with PI step control, per-state absolute tolerances
 * and Hairer's 4th-order dense output (default), and a linearly implicit Rosenbrock
 * 4(3) pair (Hairer & Wanner's L-stable ROS4, with the generated f_x; cubic Hermite dense
 * output) for stiff stretches; stiff_mode 1 switches between them on Hairer's stiffness
 * test and on the step sizes reached (docs/simulation.md).
 *
 * Re-entrant and thread-safe: all work memory is allocated per call, there is no static
 * mutable state, and the generated functions are called with their own work arrays.
 */
#include <float.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "kernels.h"  /* NLG_LANES: the lane right-hand side's width at this target level */

#ifndef casadi_int
#define casadi_int long long int
#endif
typedef double casadi_real;

/* an elementwise loop in vector ops (-fopenmp-simd): no reassociation, so the same bits */
#define NLG_PRAGMA(x) _Pragma(#x)
#define NLG_SIMD NLG_PRAGMA(omp simd)

typedef int (*nlg_fun)(const casadi_real **, casadi_real **, casadi_int *, casadi_real *, int);
typedef int (*nlg_work)(casadi_int *, casadi_int *, casadi_int *, casadi_int *);

extern int f(const casadi_real **, casadi_real **, casadi_int *, casadi_real *, int);
extern int f_work(casadi_int *, casadi_int *, casadi_int *, casadi_int *);
extern int f_x(const casadi_real **, casadi_real **, casadi_int *, casadi_real *, int);
extern int f_x_work(casadi_int *, casadi_int *, casadi_int *, casadi_int *);
extern int out(const casadi_real **, casadi_real **, casadi_int *, casadi_real *, int);
extern int out_work(casadi_int *, casadi_int *, casadi_int *, casadi_int *);
extern int sw(const casadi_real **, casadi_real **, casadi_int *, casadi_real *, int);
extern int sw_work(casadi_int *, casadi_int *, casadi_int *, casadi_int *);
extern int q(const casadi_real **, casadi_real **, casadi_int *, casadi_real *, int);
extern int q_work(casadi_int *, casadi_int *, casadi_int *, casadi_int *);
extern const casadi_int *q_sparsity_out(casadi_int);
extern int f_q(const casadi_real **, casadi_real **, casadi_int *, casadi_real *, int);
extern int f_q_work(casadi_int *, casadi_int *, casadi_int *, casadi_int *);
/* f_q emitted as straight-line C with inline math kernels (codegen/emit.py); when the emitter
 * had no C for one of f_q's operations, nlg_rhs_emitted is 0 and CasADi's f_q is called */
extern int nlg_rhs(const double *x, const double *q, double *xdot);
extern const int nlg_rhs_emitted;
/* the switching and output functions emitted the same way (CasADi's sw and out where not) */
extern int nlg_sw(const double *x, const double *p, const double *v, double *sw);
extern const int nlg_sw_emitted;
extern int nlg_out(const double *x, const double *p, double *y);
extern const int nlg_out_emitted;
/* each output alone (nlg_out_one_n of them, 0 when not emitted): the outputs a run keeps */
extern int (*const nlg_out_one[])(const double *x, const double *p, double *y);
extern const int nlg_out_one_n;
extern const casadi_int *out_sparsity_out(casadi_int);

/* status codes (Python: history.STATUSES) and reasons (Python: run_driver.REASONS, in this order) */
enum { ST_OK = 0, ST_DIVERGED = 1, ST_FAILED = 2, ST_STATE_LIMIT = 3 };
enum { R_NONE = 0, R_NONFINITE = 1, R_STATE_DIVERGED = 2, R_STATE_LIMIT = 3, R_OUTPUT_LIMIT = 4,
       R_MAX_STEPS = 5, R_STEP_UNDERFLOW = 6, R_NO_MEMORY = 7, R_BAD_INPUT = 8 };

typedef struct {
  /* sizes */
  int n, np, ny, nsw;
  /* protocol [s] */
  double t0, t_end, h0, hmax;
  double rtol;
  const double *atol;          /* [n] */
  long max_steps;
  int stiff_mode;              /* 0 explicit, 1 auto, 2 implicit */
  int layers;                  /* 1: step through switching layers */
  double layer_margin;         /* layer edge at |s| = margin * w */
  double layer_step;           /* step inside a layer: layer_step * w / |ds/dt| */
  /* samples: t_samples [n_samples] increasing, x_samples [n_samples * n], y_samples [n_samples * ny];
     y_index [ny]: the model's outputs sampled (NULL: all of them, in order) */
  long n_samples;
  const double *t_samples;
  double *x_samples;
  double *y_samples;
  const int *y_index;
  /* limits: |x_i| <= x_abs_max[i] (inf: none), y_j > y_min[j] (-inf: none; j over the sampled
     outputs; an output limit reports the model's index of the output in which) */
  const double *x_abs_max;
  double divergence_factor;
  const double *y_min;
  /* extrema of selected states for t >= ext_t0 (refined on the dense output) */
  int n_ext;
  const int *ext_index;
  double ext_t0;
  long ext_cap;
  double *ext_t;               /* [n_ext * ext_cap] */
  double *ext_x;               /* [n_ext * ext_cap] */
  long *ext_count;             /* [n_ext]; > ext_cap: overflow (only ext_cap stored) */
  /* parameter schedule: p[sched_index[j]] piecewise linear in t over knot_t, held outside */
  int n_knots, n_sched;
  const double *knot_t;        /* [n_knots] */
  const int *sched_index;      /* [n_sched] */
  const double *sched_values;  /* [n_knots * n_sched] */
  /* results */
  long steps, rejected, f_evals, jac_evals, sw_evals, layer_crossings, layer_rejects;  /* crossing:
                                 out of a layer on the other side from where it was entered */
  long stiff_steps, stiff_switches;
  long n_samples_done;
  double t_stop, h_last;
  int status, reason, which;
  double value;
} nlg_run_t;

long nlg_run_struct_size(void) { return (long)sizeof(nlg_run_t); }

/* one generated function with its own work arrays (per run: re-entrant) */
typedef struct {
  nlg_fun fun;
  const casadi_real **arg;
  casadi_real **res;
  casadi_int *iw;
  casadi_real *w;
} call_t;

static int call_init(call_t *c, nlg_fun fun, nlg_work work) {
  casadi_int sa = 0, sr = 0, si = 0, sw_ = 0;
  work(&sa, &sr, &si, &sw_);
  c->fun = fun;
  c->arg = (const casadi_real **)calloc((size_t)(sa > 3 ? sa : 3), sizeof(casadi_real *));
  c->res = (casadi_real **)calloc((size_t)(sr > 1 ? sr : 1), sizeof(casadi_real *));
  c->iw = (casadi_int *)calloc((size_t)(si > 1 ? si : 1), sizeof(casadi_int));
  c->w = (casadi_real *)calloc((size_t)(sw_ > 1 ? sw_ : 1), sizeof(casadi_real));
  return c->arg && c->res && c->iw && c->w;
}

static void call_free(call_t *c) {
  free((void *)c->arg); free(c->res); free(c->iw); free(c->w);
}

static int call3(call_t *c, const double *a0, const double *a1, const double *a2, double *r0) {
  c->arg[0] = a0; c->arg[1] = a1; c->arg[2] = a2; c->res[0] = r0;
  return c->fun(c->arg, c->res, c->iw, c->w, 0);
}

typedef struct {
  nlg_run_t *r;
  int n;
  call_t cf, cj, co, cs, cq;
  double *p;                   /* parameters at the current time (schedule applied) */
  double *qv;                  /* q(p): the parameter-only terms, for f_q */
  double *yall;                /* [the model's ny]: all outputs, when a selection has no emitted ones */
  double *xlim;                /* [n] check_states' bounds of the states xlim_at [n_lim] (state_bounds) */
  int *xlim_at, n_lim;
  const double *p0;
  long knot;                   /* schedule cursor */
} ctx_t;

static void params_at(ctx_t *c, double t) {
  nlg_run_t *r = c->r;
  if (r->n_sched <= 0 || r->n_knots <= 0) return;
  const double *kt = r->knot_t;
  long m = r->n_knots, k = c->knot;
  int j;
  if (t <= kt[0]) {
    for (j = 0; j < r->n_sched; j++) c->p[r->sched_index[j]] = r->sched_values[j];
    return;
  }
  if (t >= kt[m - 1]) {
    for (j = 0; j < r->n_sched; j++) c->p[r->sched_index[j]] = r->sched_values[(m - 1) * r->n_sched + j];
    return;
  }
  if (k < 0 || k > m - 2) k = 0;
  while (k > 0 && t < kt[k]) k--;
  while (k < m - 2 && t >= kt[k + 1]) k++;
  c->knot = k;
  double a = (t - kt[k]) / (kt[k + 1] - kt[k]);
  for (j = 0; j < r->n_sched; j++) {
    double v0 = r->sched_values[k * r->n_sched + j], v1 = r->sched_values[(k + 1) * r->n_sched + j];
    c->p[r->sched_index[j]] = v0 + a * (v1 - v0);
  }
}

static int all_finite(const double *v, int n) {
  int i;
  for (i = 0; i < n; i++) if (!isfinite(v[i])) return 0;
  return 1;
}

/* x_dot = f(x, p(t)) = f_q(x, q(p(t))); returns 0 if finite */
static int rhs(ctx_t *c, double t, const double *x, double *xd) {
  if (c->r->n_sched > 0) {     /* time-varying parameters: their terms at this stage time */
    params_at(c, t);
    call3(&c->cq, c->p, NULL, NULL, c->qv);
  }
  c->r->f_evals++;
  if (nlg_rhs_emitted ? nlg_rhs(x, c->qv, xd) : call3(&c->cf, x, c->qv, NULL, xd)) return 1;
  return all_finite(xd, c->n) ? 0 : 1;
}

/* fmax and fmin as selects (NaN ignored): inline (glibc's are calls, ~1 % of a map's
 * instructions with their callers' spills), and the lanes' error norm vectorizes with its bits */
static inline double dmax(double a, double b) { return (a > b || b != b) ? a : b; }
static inline double dmin(double a, double b) { return (a < b || b != b) ? a : b; }

static double err_norm(const nlg_run_t *r, const double *e, const double *y0, const double *y1) {
  double s = 0;
  int i;
  for (i = 0; i < r->n; i++) {
    double sc = r->atol[i] + r->rtol * dmax(fabs(y0[i]), fabs(y1[i]));
    double q = e[i] / sc;
    s += q * q;
  }
  s = sqrt(s / r->n);
  return isfinite(s) ? s : INFINITY;
}

/* --- dense output: Dormand-Prince coefficients r1..r5 or Rosenbrock (y, k1, k2, h) --- */
typedef struct {
  int kind;                    /* 0: Dormand-Prince, 1: Rosenbrock (for the counters) */
  double t, h;
  double *c;                   /* [5 n] */
  /* c is written on first use (most steps of a run have no sample, extremum or layer in them):
     from y, y1, k1 = f(y), k7 = f(y1) and, for Dormand-Prince, k[1..7] or the fifth row as the
     vector step computed it (d5 [i d5_stride]) */
  int n, ready;
  const double *y, *y1, *const *k, *d5;
  int d5_stride;
} dense_t;

/* Dormand-Prince's dense output coefficients (D1..D7) */
static const double D1 = -12715105075.0 / 11282082432.0, D3 = 87487479700.0 / 32700410799.0,
                    D4 = -10690763975.0 / 1880347072.0, D5 = 701980252875.0 / 199316789632.0,
                    D6 = -1453857185.0 / 822651844.0, D7 = 69997945.0 / 29380423.0;

/* the coefficients r1..r5 from (y, h f(y), y1, h f(y1)); r5 = 0 (the cubic Hermite) for the
 * Rosenbrock pair */
static void dense_ensure(dense_t *d) {
  if (d->ready) return;
  const int n = d->n;
  const size_t nd = (size_t)n;
  const double h = d->h, *y = d->y, *y1 = d->y1, *const *k = d->k;
  double *dc = d->c;
  int i;
  NLG_SIMD for (i = 0; i < n; i++) {
    double ydiff = y1[i] - y[i], bspl = h * k[1][i] - ydiff;
    dc[i] = y[i]; dc[nd + i] = ydiff; dc[2 * nd + i] = bspl; dc[3 * nd + i] = -h * k[7][i] + ydiff - bspl;
  }
  if (d->kind) memset(dc + 4 * nd, 0, sizeof(double) * nd);
  else if (d->d5)
    for (i = 0; i < n; i++) dc[4 * nd + i] = d->d5[(size_t)i * (size_t)d->d5_stride];
  else
    NLG_SIMD for (i = 0; i < n; i++)
      dc[4 * nd + i] = h * (D1 * k[1][i] + D3 * k[3][i] + D4 * k[4][i] + D5 * k[5][i] + D6 * k[6][i] + D7 * k[7][i]);
  d->ready = 1;
}

/* Dormand-Prince: Hairer's coefficients r1..r5; a Rosenbrock step stores r5 = 0, which is
 * the cubic Hermite interpolant of (y0, h f0, y1, h f1) */
NLG_INLINE double dense_at(const dense_t *d, int n, int i, double th) {
  const double *c = d->c;
  double t1 = 1.0 - th;
  return c[i] + th * (c[n + i] + t1 * (c[2 * n + i] + th * (c[3 * n + i] + t1 * c[4 * n + i])));
}

/* d/dtheta of the dense output */
NLG_INLINE double dense_slope(const dense_t *d, int n, int i, double th) {
  const double *c = d->c;
  double r2 = c[n + i], r3 = c[2 * n + i], r4 = c[3 * n + i], r5 = c[4 * n + i];
  double q = r3 + th * (r4 + (1 - th) * r5);
  double qd = r4 + r5 - 2 * th * r5;
  return r2 + (1 - 2 * th) * q + th * (1 - th) * qd;
}

static void dense_state(const dense_t *d, int n, double th, double *x) {
  int i;
  NLG_SIMD for (i = 0; i < n; i++) x[i] = dense_at(d, n, i, th);
}

/* extrema of the tracked states inside the accepted step [d->t, d->t + d->h] */
static void record_extrema(nlg_run_t *r, dense_t *d) {
  int n = r->n, e;
  double t_end = d->t + d->h;
  if (r->n_ext <= 0 || t_end < r->ext_t0) return;
  dense_ensure(d);
  for (e = 0; e < r->n_ext; e++) {
    int i = r->ext_index[e], k;
    double grid[4] = {0.0, 1.0 / 3.0, 2.0 / 3.0, 1.0};
    double g[4];
    for (k = 0; k < 4; k++) g[k] = dense_slope(d, n, i, grid[k]);
    for (k = 0; k < 3; k++) {
      double a = grid[k], b = grid[k + 1], ga = g[k], gb = g[k + 1];
      if (!(ga * gb < 0)) continue;
      int it;
      /* Illinois regula falsi on the slope (a cubic in theta) */
      int side = 0;
      for (it = 0; it < 60 && b - a > 1e-15; it++) {
        double m = (a * gb - b * ga) / (gb - ga);
        if (!(m > a && m < b)) m = 0.5 * (a + b);
        double gm = dense_slope(d, n, i, m);
        if (gm == 0) { a = b = m; break; }
        if (gm * ga < 0) { b = m; gb = gm; if (side == -1) ga *= 0.5; side = -1; }
        else { a = m; ga = gm; if (side == 1) gb *= 0.5; side = 1; }
      }
      double th = 0.5 * (a + b);
      double te = d->t + th * d->h;
      if (te < r->ext_t0) continue;
      long cnt = r->ext_count[e];
      if (cnt < r->ext_cap) {
        r->ext_t[e * r->ext_cap + cnt] = te;
        r->ext_x[e * r->ext_cap + cnt] = dense_at(d, n, i, th);
      }
      r->ext_count[e] = cnt + 1;
    }
  }
}

/* limits on a state vector: status or ST_OK (the reason in r) */
static int check_states_at(nlg_run_t *r, const double *x) {
  int i;
  if (!all_finite(x, r->n)) { r->reason = R_NONFINITE; r->which = -1; return ST_DIVERGED; }
  for (i = 0; i < r->n; i++) {
    double b = r->x_abs_max[i], a = fabs(x[i]);
    if (!isfinite(b)) continue;
    if (a > r->divergence_factor * b) { r->reason = R_STATE_DIVERGED; r->which = i; r->value = a; return ST_DIVERGED; }
    if (a > b) { r->reason = R_STATE_LIMIT; r->which = i; r->value = a; return ST_STATE_LIMIT; }
  }
  return ST_OK;
}

/* the bound of state i in one test: |x_i| <= state_bound(r, i) iff check_states_at finds no
 * fault in x_i (min(b, factor b) for a finite bound b; DBL_MAX, i.e. finite, for none) */
static double state_bound(const nlg_run_t *r, int i) {
  double b = r->x_abs_max[i];
  return isfinite(b) ? dmin(b, r->divergence_factor * b) : DBL_MAX;
}

/* check_states' bounds: the n_lim states with a finite bound, xlim_at[k] = i, xlim[k] its bound */
static void state_bounds(ctx_t *c) {
  const nlg_run_t *r = c->r;
  int i;
  c->n_lim = 0;
  for (i = 0; i < r->n; i++) {
    if (!isfinite(r->x_abs_max[i])) continue;
    c->xlim_at[c->n_lim] = i;
    c->xlim[c->n_lim++] = state_bound(r, i);
  }
}

/* check_states_at without a branch per state while nothing is wrong (every step and sample):
 * a sum of x_i * 0 is NaN iff some x_i is not finite, then the bounded states */
static int check_states(ctx_t *c, const double *x) {
  double z = 0;
  int i, bad = 0;
  for (i = 0; i < c->n; i++) z += x[i] * 0.0;
  for (i = 0; i < c->n_lim; i++) bad |= !(fabs(x[c->xlim_at[i]]) <= c->xlim[i]);
  return (bad || z != 0) ? check_states_at(c->r, x) : ST_OK;
}

static int near_limits(const nlg_run_t *r, const double *x) {
  int i;
  for (i = 0; i < r->n; i++)
    if (isfinite(r->x_abs_max[i]) && fabs(x[i]) > 0.5 * r->x_abs_max[i]) return 1;
  return 0;
}

/* the sampled outputs y [ny] at x (parameters c->p) */
static void sampled_outputs(ctx_t *c, const double *x, double *y) {
  const nlg_run_t *r = c->r;
  int j;
  if (!r->y_index) {
    if (nlg_out_emitted) nlg_out(x, c->p, y);
    else call3(&c->co, x, c->p, NULL, y);
  } else if (nlg_out_one_n > 0) {
    for (j = 0; j < r->ny; j++) nlg_out_one[r->y_index[j]](x, c->p, y + j);
  } else {
    if (nlg_out_emitted) nlg_out(x, c->p, c->yall);
    else call3(&c->co, x, c->p, NULL, c->yall);
    for (j = 0; j < r->ny; j++) y[j] = c->yall[r->y_index[j]];
  }
}

/* write the samples inside (t, t + h]; returns a status (limits on states and outputs) */
static int write_samples(ctx_t *c, dense_t *d) {
  nlg_run_t *r = c->r;
  int n = r->n;
  double t1 = d->t + d->h;
  while (r->n_samples_done < r->n_samples) {
    long k = r->n_samples_done;
    double ts = r->t_samples[k];
    if (ts > t1 * (1 + 1e-15) + 1e-300) break;
    double th = d->h > 0 ? (ts - d->t) / d->h : 1.0;
    dense_ensure(d);
    if (th < 0) th = 0;
    if (th > 1) th = 1;
    double *xk = r->x_samples + k * n;
    dense_state(d, n, th, xk);
    int st = check_states(c, xk);
    if (st != ST_OK) { r->t_stop = ts; return st; }
    if (r->ny > 0) {
      double *yk = r->y_samples + k * r->ny;
      int j;
      params_at(c, ts);
      sampled_outputs(c, xk, yk);
      if (!all_finite(yk, r->ny)) { r->reason = R_NONFINITE; r->which = -2; r->t_stop = ts; return ST_DIVERGED; }
      for (j = 0; j < r->ny; j++) {
        if (yk[j] <= r->y_min[j]) {
          r->reason = R_OUTPUT_LIMIT; r->which = r->y_index ? r->y_index[j] : j; r->value = yk[j]; r->t_stop = ts;
          r->n_samples_done++;
          return ST_STATE_LIMIT;
        }
      }
    }
    r->n_samples_done++;
  }
  return ST_OK;
}

/* switching outputs at (t, x) along v: s, w, sd [nsw each] in buf[3 nsw] */
static void switching(ctx_t *c, double t, const double *x, const double *v, double *buf) {
  params_at(c, t);
  c->r->sw_evals++;
  if (nlg_sw_emitted) nlg_sw(x, c->p, v, buf);
  else call3(&c->cs, x, c->p, v, buf);
}

/* largest step allowed by the layers at the start of a step (inf: none) */
static double layer_limit(const nlg_run_t *r, const double *sb) {
  int j, m = r->nsw;
  double lim = INFINITY;
  for (j = 0; j < m; j++) {
    double s = sb[j], w = sb[m + j], sd = sb[2 * m + j];
    double edge = r->layer_margin * w, inner = sd != 0 ? r->layer_step * w / fabs(sd) : INFINITY;
    if (!(w > 0) || !isfinite(s) || !isfinite(sd)) continue;
    if (fabs(s) <= edge) {
      if (inner < lim) lim = inner;
    } else if (s * sd < 0) {
      double reach = (fabs(s) - edge) / fabs(sd);
      double h = reach > inner ? reach : inner;
      if (h < lim) lim = h;
    }
  }
  return lim;
}

/* a layer jumped by the step (sign change, both ends outside the layer): theta of the edge */
static int layer_jumped(ctx_t *c, dense_t *d, const double *sb0, const double *sb1, double *xt,
                        double *vt, double *buf, double *theta) {
  nlg_run_t *r = c->r;
  int j, m = r->nsw, n = r->n, hit = 0;
  double best = 1.0;
  for (j = 0; j < m; j++) {
    double s0 = sb0[j], s1 = sb1[j];
    if (!(s0 * s1 < 0)) continue;
    if (fabs(s0) <= r->layer_margin * sb0[m + j] || fabs(s1) <= r->layer_margin * sb1[m + j]) continue;
    /* the step was not sized to the layer if it is longer than the layer at its rate */
    double a = 0.0, b = 1.0, sg = s0 > 0 ? 1.0 : -1.0;
    int it;
    dense_ensure(d);
    for (it = 0; it < 14; it++) {
      double mth = 0.5 * (a + b);
      int i;
      dense_state(d, n, mth, xt);
      for (i = 0; i < n; i++) vt[i] = dense_slope(d, n, i, mth) / d->h;
      switching(c, d->t + mth * d->h, xt, vt, buf);
      double g = sg * buf[j] - r->layer_margin * buf[m + j];
      if (g > 0) a = mth; else b = mth;
    }
    if (a < best) best = a;
    hit = 1;
  }
  *theta = best;
  return hit;
}

/* dense LU with partial pivoting (column-major A [n n]); 0 on success */
static int lu_factor(double *A, int *piv, int n) {
  int i, j, k;
  for (k = 0; k < n; k++) {
    int pk = k;
    double mx = fabs(A[k + k * n]);
    for (i = k + 1; i < n; i++) if (fabs(A[i + k * n]) > mx) { mx = fabs(A[i + k * n]); pk = i; }
    piv[k] = pk;
    if (mx == 0 || !isfinite(mx)) return 1;
    if (pk != k) for (j = 0; j < n; j++) { double t = A[k + j * n]; A[k + j * n] = A[pk + j * n]; A[pk + j * n] = t; }
    /* the multipliers, then the update column by column (contiguous; each element gets the
       same single update per k as row by row, so the same bits) */
    for (i = k + 1; i < n; i++) A[i + k * n] /= A[k + k * n];
    for (j = k + 1; j < n; j++) {
      const double u = A[k + j * n], *lk = A + k * n;
      double *col = A + j * n;
      for (i = k + 1; i < n; i++) col[i] -= lk[i] * u;
    }
  }
  return 0;
}

/* column by column (axpy on contiguous columns: no chain of dependent additions per row) */
static void lu_solve(const double *A, const int *piv, int n, double *b) {
  int i, j;
  for (i = 0; i < n; i++) { int p = piv[i]; if (p != i) { double t = b[i]; b[i] = b[p]; b[p] = t; } }
  for (j = 0; j < n; j++) {
    const double bj = b[j], *col = A + j * n;
    for (i = j + 1; i < n; i++) b[i] -= col[i] * bj;
  }
  for (j = n - 1; j >= 0; j--) {
    const double *col = A + j * n, bj = b[j] /= col[j];
    for (i = 0; i < j; i++) b[i] -= col[i] * bj;
  }
}

/* Dormand-Prince 5(4) coefficients */
/* the stage times c_s (index s = 1..7) */
static const double DP_C[8] = {0.0, 0.0, 0.2, 0.3, 0.8, 8.0 / 9.0, 1.0, 1.0};
static const double A21 = 0.2, A31 = 3.0 / 40.0, A32 = 9.0 / 40.0;
static const double A41 = 44.0 / 45.0, A42 = -56.0 / 15.0, A43 = 32.0 / 9.0;
static const double A51 = 19372.0 / 6561.0, A52 = -25360.0 / 2187.0, A53 = 64448.0 / 6561.0, A54 = -212.0 / 729.0;
static const double A61 = 9017.0 / 3168.0, A62 = -355.0 / 33.0, A63 = 46732.0 / 5247.0, A64 = 49.0 / 176.0,
                    A65 = -5103.0 / 18656.0;
static const double A71 = 35.0 / 384.0, A73 = 500.0 / 1113.0, A74 = 125.0 / 192.0, A75 = -2187.0 / 6784.0,
                    A76 = 11.0 / 84.0;
static const double E1 = 71.0 / 57600.0, E3 = -71.0 / 16695.0, E4 = 71.0 / 1920.0, E5 = -17253.0 / 339200.0,
                    E6 = 22.0 / 525.0, E7 = -1.0 / 40.0;
/* ROS4 (Hairer & Wanner, Solving ODEs II, sec. IV.7): L-stable order 4 with an L-stable
 * embedded order 3, 4 stages, 3 f evaluations (stage 4 reuses stage 3's). In the form
 * (I - h g J) K_i = h g f(t + a_i h, y + sum_j a_ij K_j) + g sum_j c_ij K_j + g g_i h^2 df/dt,
 * y1 = y + sum m_i K_i, error = sum e_i K_i. */
static const double RG = 0.57282;
static const double RA21 = 2.0, RA31 = 1.867943637803922, RA32 = 0.2344449711399156;
static const double RC21 = -7.137615036412310, RC31 = 2.580708087951457, RC32 = 0.6515950076447975,
                    RC41 = -2.137148994382534, RC42 = -0.3214669691237626, RC43 = -0.6949742501781779;
static const double RM1 = 2.255570073418735, RM2 = 0.2870493262186792, RM3 = 0.4353179431840180,
                    RM4 = 1.093502252409163;
static const double RE1 = -0.2815431932141155, RE2 = -0.07276199124938920, RE3 = -0.1082196201495311,
                    RE4 = -1.093502252409163;
static const double RAL2 = 1.14564, RAL3 = 0.6552168638155900;
static const double RG1 = 0.57282, RG2 = -1.769193891319233, RG3 = 0.7592633437920482,
                    RG4 = -0.1049021087100450;

/* ---- one run as a lane: the integrator's state between step attempts ----
 *
 * A run is a lane: lane_open sets it up, and then every step attempt is lane_head (step size,
 * limits, the end), the stages (dp_stages for a batch of explicit lanes, ros4_attempt for a
 * stiff one) and lane_tail (error test, layers, samples, extrema, control), until one of them
 * finishes the run (lane_close). nlg_run is one lane; nlg_run_batch advances up to
 * nlg_rhs_lanes_n lanes in lockstep, so that the explicit stages of all of them evaluate f in
 * one call of the SIMD-lane right-hand side, and refills a lane from its queue when its run
 * ends. The lane right-hand side gives the scalar one's bits, so a run's result does not
 * depend on the lanes it shared its steps with. */
#define NLG_MAX_LANES 8

typedef struct {
  nlg_run_t *r;
  ctx_t c;
  double *mem, *qv;
  int *piv, *side;
  double *y, *y1, *ys, *k[8], *er, *dc, *xt, *vt, *f1, *f2, *ft, *sb0, *sb1, *sbt, *J, *W;  /* k[1..7] */
  dense_t d;
  double t, T, hmax, h, hctrl, errn, log_facold, h_explicit, jac_t, h_keep;  /* log_facold: ln max(err, 1e-4) */
  int st, use_layers, stiff, jac_ok, last_rejected, limited, clipped, bad, q_changed;
  long iasti, nonsti, slow_stiff, quiet_until, knot_next;
  int stiff_paid, backoff;     /* this stiff stretch reached STIFF_GAIN; stretches in a row that did not */
  int vec_tail;                /* the vector step computed dc's fifth row (d.d5) and stiff_num, stiff_den */
  double stiff_num, stiff_den; /* the stiffness test's sums over the states */
  int y1_in_bounds;            /* the vector step found y1 within check_states' bounds */
  int col;                     /* where the vector step's columns hold y and k1 (lane_tail): 0 not
                                  (gather them), COL_KEPT in Y and K1 (a vector step rejected),
                                  COL_NEXT in Y1 and K7 (one accepted) */
  double pi_lg, pi_fac;        /* the vector step's pi_control values for this lane's error */
} lane_t;

static const double HMIN_REL = 1e-14;
enum { COL_NONE = 0, COL_KEPT = 1, COL_NEXT = 2 };

/* Hairer's PI controller, err^0.17 / facold^0.04, in logarithms (lg = ln max(err, 1e-10), fac =
 * exp(0.17 lg - 0.04 log_facold)): one log and one exp per step instead of two pow, by the inline
 * kernels of kernels.h so that the vector step computes them for all its lanes in one pass with
 * the scalar bits (per lane, glibc's log and exp were ~4.6 % of a map's time on AVX-512) */
NLG_INLINE void pi_control(double err, double log_facold, double *lg, double *fac) {
  *lg = nlg_klog(dmax(err, 1e-10));
  *fac = nlg_kexp((0.2 - 0.04 * 0.75) * *lg - 0.04 * log_facold);
}
/* stiffness switching (docs/simulation.md): the implicit pair is kept while its steps are at
 * least STIFF_GAIN times the explicit step it took over from (a ROS4 step, f_x, LU and three
 * scalar f, costs about that many Dormand-Prince steps of a run in SIMD lanes); after
 * STIFF_SLOW shorter steps the run goes back to the explicit pair, whose stiffness test then
 * waits STIFF_QUIET steps, doubled after each stretch that never reached the gain (up to
 * 2^STIFF_BACKOFF_MAX times) */
#define STIFF_GAIN 8.0
#define STIFF_SLOW 20
#define STIFF_QUIET 200
#define STIFF_BACKOFF_MAX 6
/* ln 1e-4: the PI controller's floor on the previous error */
static const double LOG_ERR_FLOOR = -9.2103403719761836;

static void lane_close(lane_t *L) {
  nlg_run_t *r = L->r;
  r->status = L->st;
  r->h_last = L->h;
  free(L->mem); free(L->piv); free(L->qv); free(L->side);
  call_free(&L->c.cf); call_free(&L->c.cj); call_free(&L->c.co); call_free(&L->c.cs); call_free(&L->c.cq);
  L->mem = NULL; L->piv = NULL; L->qv = NULL; L->side = NULL;
}

/* set up run r from x0 [n], p [np]; 1: ready for its first step, 0: already finished */
static int lane_open(lane_t *L, nlg_run_t *r, const double *x0, const double *p) {
  int n = r->n, i;
  memset(L, 0, sizeof *L);
  L->r = r; L->c.r = r; L->c.n = n; L->c.p0 = p; L->c.knot = 0; L->q_changed = 1;
  r->steps = r->rejected = r->f_evals = r->jac_evals = r->sw_evals = 0;
  r->layer_crossings = r->layer_rejects = r->stiff_steps = r->stiff_switches = 0;
  r->n_samples_done = 0; r->status = ST_OK; r->reason = R_NONE; r->which = -1; r->value = 0;
  r->t_stop = r->t0; r->h_last = 0;
  for (i = 0; i < r->n_ext; i++) r->ext_count[i] = 0;
  if (n <= 0 || r->t_end <= r->t0 || r->rtol <= 0) { r->status = ST_FAILED; r->reason = R_BAD_INPUT; return 0; }

  int nsw = r->nsw, msw = nsw > 0 ? nsw : 1;
  size_t nd = (size_t)n;
  size_t ny_all = (size_t)out_sparsity_out(0)[0];
  L->mem = (double *)calloc(nd * 30 + (size_t)r->np + 9 * (size_t)msw + nd * nd * 2 + nd + ny_all + 1, sizeof(double));
  L->piv = (int *)calloc(2 * nd, sizeof(int));  /* and check_states' xlim_at */
  L->side = (int *)calloc((size_t)msw, sizeof(int));  /* last side out of each layer */
  casadi_int nq = q_sparsity_out(0)[0];
  L->qv = (double *)calloc((size_t)(nq > 0 ? nq : 1), sizeof(double));
  int ok = L->mem && L->piv && L->qv && L->side;
  ctx_t *c = &L->c;
  ok = ok && call_init(&c->cf, f_q, f_q_work) && call_init(&c->cj, f_x, f_x_work) && call_init(&c->co, out, out_work)
       && call_init(&c->cs, sw, sw_work) && call_init(&c->cq, q, q_work);
  if (!ok) { L->st = ST_FAILED; r->reason = R_NO_MEMORY; lane_close(L); return 0; }
  double *m = L->mem;
  L->y = m; m += nd; L->y1 = m; m += nd; L->ys = m; m += nd;
  for (i = 1; i <= 7; i++) { L->k[i] = m; m += nd; }
  L->er = m; m += nd; L->dc = m; m += 5 * nd; L->xt = m; m += nd; L->vt = m; m += nd;
  L->f1 = m; m += nd; L->f2 = m; m += nd; L->ft = m; m += nd;  /* ft: df/dt under a schedule */
  c->p = m; m += r->np;
  L->sb0 = m; m += 3 * msw; L->sb1 = m; m += 3 * msw; L->sbt = m; m += 3 * msw;
  L->J = m; m += nd * nd; L->W = m; m += nd * nd; c->xlim = m; m += nd; c->yall = m;
  c->qv = L->qv;
  c->xlim_at = L->piv + nd;
  state_bounds(c);
  memcpy(c->p, p, sizeof(double) * (size_t)r->np);
  params_at(c, r->t0);
  call3(&c->cq, c->p, NULL, NULL, c->qv);  /* the parameter-only terms, once (no schedule) */
  memcpy(L->y, x0, sizeof(double) * nd);

  double *y = L->y, *k1 = L->k[1], *dc = L->dc;
  L->d.c = dc; L->d.n = n; L->d.k = (const double *const *)L->k;
  L->t = r->t0; L->T = r->t_end;
  L->hmax = r->hmax > 0 ? r->hmax : (L->T - r->t0);
  L->st = ST_OK;
  /* the sample at t0 (if requested) */
  if (r->n_samples > 0 && r->t_samples[0] <= L->t) {
    L->d.kind = 0; L->d.t = L->t; L->d.h = 0; L->d.ready = 1;
    for (i = 0; i < n; i++) { dc[i] = y[i]; dc[nd + i] = dc[2 * nd + i] = dc[3 * nd + i] = dc[4 * nd + i] = 0; }
    L->st = write_samples(c, &L->d);
    if (L->st != ST_OK) { lane_close(L); return 0; }
  }
  if (rhs(c, L->t, y, k1)) { L->st = ST_FAILED; r->reason = R_NONFINITE; r->which = -3; lane_close(L); return 0; }
  L->st = check_states(c, y);
  if (L->st != ST_OK) { lane_close(L); return 0; }
  /* initial step (Hairer's HINIT, simplified) */
  double h = r->h0;
  if (!(h > 0)) {
    double dn = 0, fn = 0;
    for (i = 0; i < n; i++) {
      double sc = r->atol[i] + r->rtol * fabs(y[i]);
      dn += (y[i] / sc) * (y[i] / sc); fn += (k1[i] / sc) * (k1[i] / sc);
    }
    dn = sqrt(dn / n); fn = sqrt(fn / n);
    h = (dn < 1e-5 || fn < 1e-5) ? 1e-6 : 0.01 * dn / fn;
    if (h > 1e-3) h = 1e-3;
  }
  if (h > L->hmax) h = L->hmax;
  L->h = h;
  L->use_layers = r->layers && nsw > 0;
  if (L->use_layers) {
    switching(c, L->t, y, k1, L->sb0);
    for (i = 0; i < nsw; i++)
      if (fabs(L->sb0[i]) > r->layer_margin * L->sb0[nsw + i]) L->side[i] = L->sb0[i] > 0 ? 1 : -1;
  }
  L->stiff = r->stiff_mode == 2;
  L->log_facold = LOG_ERR_FLOOR;
  L->jac_t = -1;
  return 1;
}

/* the start of a step attempt: its size (layers, knots, the end) and the step limits;
 * 1: attempt it, 0: the run has finished (closed) */
static int lane_head(lane_t *L) {
  nlg_run_t *r = L->r;
  double t = L->t, T = L->T, h = L->h;
  if (!(t < T)) { lane_close(L); return 0; }
  if (r->steps + r->rejected >= r->max_steps) {
    L->st = near_limits(r, L->y) ? ST_DIVERGED : ST_FAILED; r->reason = R_MAX_STEPS; lane_close(L); return 0;
  }
  L->hctrl = h > L->h_keep ? h : L->h_keep;
  double hl = L->use_layers ? layer_limit(r, L->sb0) : INFINITY;
  L->limited = hl < h;
  if (L->limited) h = hl;
  L->clipped = 0;
  /* land on the schedule's knots (its kinks): never step across one */
  if (r->n_sched > 0) {
    while (L->knot_next < r->n_knots && r->knot_t[L->knot_next] <= t * (1 + 1e-15)) L->knot_next++;
    if (L->knot_next < r->n_knots && r->knot_t[L->knot_next] < T && t + h > r->knot_t[L->knot_next]) {
      h = r->knot_t[L->knot_next] - t; L->limited = 1;
    }
  }
  if (t + h >= T || t + 1.01 * h >= T) { h = T - t; L->clipped = 1; }
  L->h = h;
  if (h < HMIN_REL * dmax(fabs(t), 1.0)) {
    L->st = near_limits(r, L->y) ? ST_DIVERGED : ST_FAILED; r->reason = R_STEP_UNDERFLOW; lane_close(L); return 0;
  }
  L->bad = 0;
  L->vec_tail = 0;
  return 1;
}

/* Dormand-Prince stage s (2..7) of a lane: its input (y1, or ys for stage 6) and time c_s */
static double dp_stage_input(lane_t *L, int s) {
  int n = L->r->n, i;
  double h = L->h, *y = L->y, *y1 = L->y1;
  double *k1 = L->k[1], *k2 = L->k[2], *k3 = L->k[3], *k4 = L->k[4], *k5 = L->k[5], *k6 = L->k[6];
  switch (s) {
    case 2: for (i = 0; i < n; i++) y1[i] = y[i] + h * A21 * k1[i]; break;
    case 3: for (i = 0; i < n; i++) y1[i] = y[i] + h * (A31 * k1[i] + A32 * k2[i]); break;
    case 4: for (i = 0; i < n; i++) y1[i] = y[i] + h * (A41 * k1[i] + A42 * k2[i] + A43 * k3[i]); break;
    case 5:
      for (i = 0; i < n; i++) y1[i] = y[i] + h * (A51 * k1[i] + A52 * k2[i] + A53 * k3[i] + A54 * k4[i]);
      break;
    case 6:
      for (i = 0; i < n; i++)
        L->ys[i] = y[i] + h * (A61 * k1[i] + A62 * k2[i] + A63 * k3[i] + A64 * k4[i] + A65 * k5[i]);
      break;
    default:
      for (i = 0; i < n; i++)
        y1[i] = y[i] + h * (A71 * k1[i] + A73 * k3[i] + A74 * k4[i] + A75 * k5[i] + A76 * k6[i]);
  }
  return DP_C[s];
}

static void dp_error(lane_t *L) {
  int n = L->r->n, i;
  double h = L->h, **k = L->k;
  if (L->bad) { L->errn = INFINITY; return; }
  for (i = 0; i < n; i++)
    L->er[i] = h * (E1 * k[1][i] + E3 * k[3][i] + E4 * k[4][i] + E5 * k[5][i] + E6 * k[6][i] + E7 * k[7][i]);
  L->errn = err_norm(L->r, L->er, L->y, L->y1);
}

/* the lane right-hand side: NLG_LANES points per call, point-minor layout (codegen/emit.py) */
extern nlg_int nlg_rhs_lanes(const double *x, const double *q, double *xdot, nlg_int *bad);
extern nlg_int nlg_rhs_lanes_small(const double *x, const double *q, double *xdot, nlg_int *bad);
extern const int nlg_rhs_lanes_n;
/* fewer explicit lanes than this in a stage: the scalar f per lane is cheaper (the lane f in
 * full-width vectors costs about what two scalar f do: coulomb9 8 x 25.5 ns against 176-210 ns
 * a point) */
#define NLG_VECTOR_MIN 2

/* the lanes' explicit step in point-minor layout (element i of column l at [i nl + l]) */
typedef struct {
  int n, nq;                       /* nl = NLG_LANES columns */
  double *q;                       /* [nq nl] the parameter terms */
  double *y, *k[8], *x, *ys, *y1;  /* [n nl] each (k[1..7]); x: the input of stages 2-5 */
  double *atol, *d5, *xlim;        /* [n nl]; d5: the dense output's fifth coefficient row; xlim:
                                      check_states' bounds per state (DBL_MAX: none) */
  double h[NLG_MAX_LANES], rtol[NLG_MAX_LANES], ss[NLG_MAX_LANES];
  double num[NLG_MAX_LANES], den[NLG_MAX_LANES];  /* the stiffness test's sums */
  double facold[NLG_MAX_LANES], pi_lg[NLG_MAX_LANES], pi_fac[NLG_MAX_LANES];  /* pi_control's */
  nlg_int bad[NLG_MAX_LANES];
  int full_left;                   /* calls of the full lane f before the small-angle one again */
  double *mem;                     /* the one block of the arrays (which trade places) */
} vec_t;

/* after an angle left the small-angle kernels' range: this many calls of the full lane f (a run
 * beyond pi/4, e.g. a large start or rake angle, pays about one extra call in this many) */
#define NLG_SMALL_PAUSE 256

/* f of the lanes idx[0..m) at the points in[]: the lane f with the small-angle kernels
 * (nlg_rhs_lanes_small, codegen/emit.py), and where one of those lanes had an angle beyond pi/4,
 * all lanes again with the full kernels, which give the same bits; v->bad then flags the lanes
 * that need the scalar f (libm) */
static nlg_int lane_rhs(vec_t *v, const int *idx, int m, const double *in, double *ks) {
  int e;
  if (v->full_left > 0) { v->full_left--; return nlg_rhs_lanes(in, v->q, ks, v->bad); }
  nlg_int any = nlg_rhs_lanes_small(in, v->q, ks, v->bad), range = 0;  /* any: all columns' */
  for (e = 0; any && e < m; e++) range |= v->bad[idx[e]];  /* the runs' columns only */
  if (NLG_UNLIKELY(range & NLG_BAD_RANGE)) {
    v->full_left = NLG_SMALL_PAUSE;
    any = nlg_rhs_lanes(in, v->q, ks, v->bad);
  }
  return any;
}

static int vec_init(vec_t *v, int n, int nq) {
  const int nl = NLG_LANES;
  int j;
  memset(v, 0, sizeof *v);
  v->n = n; v->nq = nq;
  size_t sz = (size_t)n * (size_t)nl;
  double *mem = (double *)calloc(sz * 14 + (size_t)(nq > 0 ? nq : 1) * (size_t)nl, sizeof(double));
  if (!mem) return 0;
  v->mem = mem;
  v->y = mem; mem += sz;
  for (j = 1; j <= 7; j++) { v->k[j] = mem; mem += sz; }
  v->x = mem; mem += sz; v->ys = mem; mem += sz; v->y1 = mem; mem += sz; v->atol = mem; mem += sz;
  v->d5 = mem; mem += sz; v->xlim = mem; mem += sz;
  v->q = mem;
  return 1;
}

/* the explicit stages and error norms of the lanes idx[0..m) at once (lane slot c is column c):
 * the same operations as dp_stage_input / rhs / dp_error, element by element, so the same bits */
static void dp_stages_vec(lane_t *lanes, const int *idx, int m, vec_t *v) {
  enum { nl = NLG_LANES };  /* a constant: the lane loops below are one vector operation each */
  const int n = v->n;
  int e, i, l, s;
  const double *h = v->h;
  int any_sched = 0;
  /* y <- y1 and k1 <- k7 of the lanes whose last vector step was accepted, by trading the arrays
     (COL_NEXT); the others' y and k1 are copied into their columns */
  double *tr = v->y; v->y = v->y1; v->y1 = tr;
  tr = v->k[1]; v->k[1] = v->k[7]; v->k[7] = tr;
  for (e = 0; e < m; e++) {
    lane_t *L = &lanes[idx[e]];
    int c = idx[e];
    if (L->col == COL_KEPT)  /* its y and k1 were in Y and K1: now in Y1 and K7 */
      for (i = 0; i < n; i++) { v->y[i * nl + c] = v->y1[i * nl + c]; v->k[1][i * nl + c] = v->k[7][i * nl + c]; }
    else if (L->col != COL_NEXT)
      for (i = 0; i < n; i++) { v->y[i * nl + c] = L->y[i]; v->k[1][i * nl + c] = L->k[1][i]; }
    v->h[c] = L->h;
    v->facold[c] = L->log_facold;
    any_sched |= L->r->n_sched > 0;
    if (L->q_changed) {  /* a new run in this lane (or new parameter terms): its columns */
      for (i = 0; i < v->nq; i++) v->q[i * nl + c] = L->qv[i];
      for (i = 0; i < n; i++) v->atol[i * nl + c] = L->r->atol[i];
      v->rtol[c] = L->r->rtol;
      for (i = 0; i < n; i++) v->xlim[i * nl + c] = state_bound(L->r, i);
      L->q_changed = 0;
    }
  }
  const double *Y = v->y, *K1 = v->k[1], *K2 = v->k[2], *K3 = v->k[3], *K4 = v->k[4], *K5 = v->k[5],
               *K6 = v->k[6], *K7 = v->k[7];
  /* the finiteness of each lane's f over the six stages in vector ops: a sum of f_i * 0 is NaN
     iff some f_i is infinite or NaN (IEEE: the product is not folded without -ffast-math) */
  double zero_sum[NLG_MAX_LANES] = {0};
  for (s = 2; s <= 7; s++) {
    double *in = s == 6 ? v->ys : s == 7 ? v->y1 : v->x;
    switch (s) {  /* outside the state loop: one jump per stage, not one per state */
      case 2:
        for (i = 0; i < n * nl; i += nl)
          NLG_SIMD for (l = 0; l < nl; l++) in[i + l] = Y[i + l] + h[l] * A21 * K1[i + l];
        break;
      case 3:
        for (i = 0; i < n * nl; i += nl)
          NLG_SIMD for (l = 0; l < nl; l++) in[i + l] = Y[i + l] + h[l] * (A31 * K1[i + l] + A32 * K2[i + l]);
        break;
      case 4:
        for (i = 0; i < n * nl; i += nl)
          NLG_SIMD for (l = 0; l < nl; l++)
            in[i + l] = Y[i + l] + h[l] * (A41 * K1[i + l] + A42 * K2[i + l] + A43 * K3[i + l]);
        break;
      case 5:
        for (i = 0; i < n * nl; i += nl)
          NLG_SIMD for (l = 0; l < nl; l++)
            in[i + l] = Y[i + l] + h[l] * (A51 * K1[i + l] + A52 * K2[i + l] + A53 * K3[i + l] + A54 * K4[i + l]);
        break;
      case 6:
        for (i = 0; i < n * nl; i += nl)
          NLG_SIMD for (l = 0; l < nl; l++)
            in[i + l] = Y[i + l] + h[l] * (A61 * K1[i + l] + A62 * K2[i + l] + A63 * K3[i + l] + A64 * K4[i + l]
                                           + A65 * K5[i + l]);
        break;
      default:
        for (i = 0; i < n * nl; i += nl)
          NLG_SIMD for (l = 0; l < nl; l++)
            in[i + l] = Y[i + l] + h[l] * (A71 * K1[i + l] + A73 * K3[i + l] + A74 * K4[i + l] + A75 * K5[i + l]
                                           + A76 * K6[i + l]);
    }
    for (e = 0; any_sched && e < m; e++) {  /* time-varying parameters: their terms at this stage's time */
      lane_t *L = &lanes[idx[e]];
      if (L->r->n_sched <= 0) continue;
      params_at(&L->c, L->t + DP_C[s] * L->h);
      call3(&L->c.cq, L->c.p, NULL, NULL, L->c.qv);
      for (i = 0; i < v->nq; i++) v->q[i * nl + idx[e]] = L->qv[i];
    }
    double *ks = v->k[s];
    nlg_int any_bad = lane_rhs(v, idx, m, in, ks);
    for (e = 0; any_bad && e < m; e++) {
      lane_t *L = &lanes[idx[e]];
      int c = idx[e];
      if (v->bad[c]) {  /* outside a lane kernel's range: the scalar f (libm) for this lane */
        for (i = 0; i < n; i++) L->xt[i] = in[i * nl + c];
        L->bad |= nlg_rhs(L->xt, L->qv, L->f1) != 0;
        for (i = 0; i < n; i++) ks[i * nl + c] = L->f1[i];
      }
    }
    for (i = 0; i < n; i++) {
      const int o = i * nl;
      NLG_SIMD for (l = 0; l < nl; l++) zero_sum[l] += ks[o + l] * 0.0;
    }
  }
  for (e = 0; e < m; e++) if (zero_sum[idx[e]] != 0.0) lanes[idx[e]].bad = 1;
  const double *Y1 = v->y1, *AT = v->atol;
  for (l = 0; l < nl; l++) v->ss[l] = 0;
  for (i = 0; i < n; i++) {
    const int o = i * nl;
    NLG_SIMD for (l = 0; l < nl; l++) {
      double er = h[l] * (E1 * K1[o + l] + E3 * K3[o + l] + E4 * K4[o + l] + E5 * K5[o + l] + E6 * K6[o + l]
                          + E7 * K7[o + l]);
      double sc = AT[o + l] + v->rtol[l] * dmax(fabs(Y[o + l]), fabs(Y1[o + l]));
      double q = er / sc;
      v->ss[l] += q * q;
    }
  }
  NLG_SIMD for (l = 0; l < nl; l++) v->ss[l] = sqrt(v->ss[l] / n);  /* the error norms, in one vector op */
  /* the step controller's log and exp for every lane at once (pi_control's operations, so its
     bits; a lane whose step fails the error test does not use them: 1 keeps them finite) */
  NLG_SIMD for (l = 0; l < nl; l++) {
    double err = v->ss[l] <= 1.0 ? v->ss[l] : 1.0;
    pi_control(err, v->facold[l], &v->pi_lg[l], &v->pi_fac[l]);
  }
  /* what lane_tail would compute from k3..k6 and ys, here in vector ops (the same expressions
     in the same order, so the same bits): the dense output's fifth row and the stiffness
     test's sums; then only y1, k7 and these go back to the lanes */
  const double *YS = v->ys;
  for (l = 0; l < nl; l++) v->num[l] = v->den[l] = 0;
  for (i = 0; i < n; i++) {
    const int o = i * nl;
    NLG_SIMD for (l = 0; l < nl; l++) {
      v->d5[o + l] = h[l] * (D1 * K1[o + l] + D3 * K3[o + l] + D4 * K4[o + l] + D5 * K5[o + l] + D6 * K6[o + l]
                             + D7 * K7[o + l]);
      double a = K7[o + l] - K6[o + l], b = Y1[o + l] - YS[o + l];
      v->num[l] += a * a;
      v->den[l] += b * b;
    }
  }
  /* check_states' one pass on y1 for every lane at once: NaN, inf and a bound exceeded all fail
     |y1_i| <= xlim_i (lane_tail then runs check_states for the status) */
  nlg_int out_of_bounds[NLG_MAX_LANES] = {0};
  for (i = 0; i < n; i++) {
    const int o = i * nl;
    NLG_SIMD for (l = 0; l < nl; l++) out_of_bounds[l] |= !(fabs(Y1[o + l]) <= v->xlim[o + l]);
  }
  for (e = 0; e < m; e++) {  /* back to the lane: what lane_tail reads */
    lane_t *L = &lanes[idx[e]];
    int c = idx[e];
    double sn = v->ss[c];
    L->r->f_evals += 6;  /* stages 2..7 */
    L->errn = L->bad ? INFINITY : isfinite(sn) ? sn : INFINITY;
    for (i = 0; i < n; i++) { L->y1[i] = Y1[i * nl + c]; L->k[7][i] = K7[i * nl + c]; }
    L->d.d5 = v->d5 + c; L->d.d5_stride = nl;  /* read by lane_tail before the next vector step */
    L->stiff_num = v->num[c]; L->stiff_den = v->den[c];
    L->y1_in_bounds = !out_of_bounds[c];
    L->pi_lg = v->pi_lg[c]; L->pi_fac = v->pi_fac[c];
    L->vec_tail = 1;
  }
}

/* the explicit stages of the lanes idx[0..m): in lanes (v, at least NLG_VECTOR_MIN of them) or
 * one by one with the scalar f */
static void dp_stages(lane_t *lanes, const int *idx, int m, vec_t *v) {
  int s, e;
  if (v && m >= NLG_VECTOR_MIN) { dp_stages_vec(lanes, idx, m, v); return; }
  for (s = 2; s <= 7; s++)
    for (e = 0; e < m; e++) {
      lane_t *L = &lanes[idx[e]];
      double cs = dp_stage_input(L, s);
      L->bad |= rhs(&L->c, L->t + cs * L->h, s == 6 ? L->ys : L->y1, L->k[s]);
    }
  for (e = 0; e < m; e++) dp_error(&lanes[idx[e]]);
}

/* a Rosenbrock ROS4 attempt: W = I - h g J, Jacobian at the step start (reused after a rejection) */
static void ros4_attempt(lane_t *L) {
  nlg_run_t *r = L->r;
  ctx_t *c = &L->c;
  int n = r->n, i, bad = 0;
  double t = L->t, h = L->h, *y = L->y, *y1 = L->y1, *k1 = L->k[1], *ft = L->ft, *J = L->J, *W = L->W;
  double *k2 = L->k[2], *k3 = L->k[3], *k4 = L->k[4], *k5 = L->k[5], *k7 = L->k[7], *f1 = L->f1, *f2 = L->f2;
  if (!L->jac_ok || L->jac_t != t) {
    params_at(c, t);
    r->jac_evals++;
    call3(&c->cj, y, c->p, NULL, J);
    L->jac_ok = all_finite(J, n * n); L->jac_t = t;
    if (L->jac_ok && r->n_sched > 0) {  /* df/dt of the schedule (forward difference) */
      double dt = 1e-7 * dmax(fabs(t), 1e-3);
      L->jac_ok = !rhs(c, t + dt, y, ft);
      for (i = 0; i < n; i++) ft[i] = (ft[i] - k1[i]) / dt;
    }
  }
  if (!L->jac_ok) { L->errn = INFINITY; return; }
  double hg = h * RG, h2 = h * h * RG;
  int dft = r->n_sched > 0;
  for (i = 0; i < n * n; i++) W[i] = -hg * J[i];
  for (i = 0; i < n; i++) W[i + i * n] += 1.0;
  if (lu_factor(W, L->piv, n)) { L->errn = INFINITY; return; }
  /* K1..K4 in k2..k5; F2, F3 in f1, f2 */
  for (i = 0; i < n; i++) k2[i] = hg * k1[i] + (dft ? h2 * RG1 * ft[i] : 0);
  lu_solve(W, L->piv, n, k2);
  for (i = 0; i < n; i++) y1[i] = y[i] + RA21 * k2[i];
  bad |= rhs(c, t + RAL2 * h, y1, f1);
  for (i = 0; i < n; i++) k3[i] = hg * f1[i] + RG * RC21 * k2[i] + (dft ? h2 * RG2 * ft[i] : 0);
  lu_solve(W, L->piv, n, k3);
  for (i = 0; i < n; i++) y1[i] = y[i] + RA31 * k2[i] + RA32 * k3[i];
  bad |= rhs(c, t + RAL3 * h, y1, f2);
  for (i = 0; i < n; i++)
    k4[i] = hg * f2[i] + RG * (RC31 * k2[i] + RC32 * k3[i]) + (dft ? h2 * RG3 * ft[i] : 0);
  lu_solve(W, L->piv, n, k4);
  for (i = 0; i < n; i++)
    k5[i] = hg * f2[i] + RG * (RC41 * k2[i] + RC42 * k3[i] + RC43 * k4[i]) + (dft ? h2 * RG4 * ft[i] : 0);
  lu_solve(W, L->piv, n, k5);
  for (i = 0; i < n; i++) {
    y1[i] = y[i] + RM1 * k2[i] + RM2 * k3[i] + RM3 * k4[i] + RM4 * k5[i];
    L->er[i] = RE1 * k2[i] + RE2 * k3[i] + RE3 * k4[i] + RE4 * k5[i];
  }
  L->errn = bad ? INFINITY : err_norm(r, L->er, y, y1);
  /* f at the new point: the dense output's end slope and the next step's first stage */
  if (L->errn <= 1.0 && rhs(c, t + h, y1, k7)) L->errn = INFINITY;
}

/* the end of a step attempt: accept (dense output, layers, samples, extrema, stiffness,
 * control) or reject; 1: the run goes on, 0: it has finished (closed) */
static int lane_tail(lane_t *L) {
  nlg_run_t *r = L->r;
  ctx_t *c = &L->c;
  int n = r->n, nsw = r->nsw, i;
  double t = L->t, T = L->T, h = L->h, errn = L->errn, hnew;
  double *y = L->y, *y1 = L->y1, *ys = L->ys, **k = L->k;
  dense_t *d = &L->d;
  int stiff = L->stiff;
  L->col = L->vec_tail ? COL_KEPT : COL_NONE;  /* y and k1 stay (a rejection, a layer's redo) */
  if (!(errn <= 1.0)) {
    r->rejected++;
    if (!isfinite(errn)) hnew = 0.25 * h;
    else if (!stiff) hnew = h / dmin(10.0, pow(errn, 0.2 - 0.04 * 0.75) / 0.9);
    else hnew = h * dmax(0.2, 0.9 * pow(errn, -0.25));
    L->last_rejected = 1;
    L->h = hnew;
    return 1;
  }
  /* accepted by the error test: dense output (on first use), layer check, samples, extrema */
  d->t = t; d->h = h;
  d->kind = stiff;
  d->ready = 0;
  d->y = y; d->y1 = y1;
  if (stiff || !L->vec_tail) d->d5 = NULL;  /* (else the vector step set it) */
  if (L->use_layers) {
    switching(c, t + h, y1, k[7], L->sb1);
    double th;
    if (!L->limited && layer_jumped(c, d, L->sb0, L->sb1, L->xt, L->vt, L->sbt, &th)) {
      r->layer_rejects++;
      double hn = th * h;
      double inner = INFINITY;
      int j;
      for (j = 0; j < nsw; j++) {
        double sd = L->sb0[2 * nsw + j];
        if (sd != 0) { double v = r->layer_step * L->sb0[nsw + j] / fabs(sd); if (v < inner) inner = v; }
      }
      if (hn < inner) hn = inner < h ? inner : 0.5 * h;
      if (hn >= h) hn = 0.5 * h;
      L->h_keep = L->hctrl;
      L->h = hn;
      return 1;  /* redo from t with the shorter step; the controller's h is kept below */
    }
    int j;
    /* a crossing: out of the layer on the other side from where it was entered (sign
       changes inside the layer, e.g. while stuck, are not crossings) */
    for (j = 0; j < nsw; j++) {
      double s1 = L->sb1[j];
      if (fabs(s1) > r->layer_margin * L->sb1[nsw + j]) {
        int now = s1 > 0 ? 1 : -1;
        if (L->side[j] != 0 && now != L->side[j]) r->layer_crossings++;
        L->side[j] = now;
      }
    }
  }
  int st = write_samples(c, d);
  if (st == ST_OK) record_extrema(r, d);
  /* stiffness test on the explicit step (Hairer): h |lambda| from k7 - k6 over y1 - ys */
  if (!stiff && r->stiff_mode == 1) {
    double num = L->stiff_num, den = L->stiff_den;
    if (!L->vec_tail) {
      num = den = 0;
      for (i = 0; i < n; i++) {
        double a = k[7][i] - k[6][i], b = y1[i] - ys[i];
        num += a * a; den += b * b;
      }
    }
    if (den > 0 && r->steps >= L->quiet_until) {
      double hl2 = h * sqrt(num / den);
      if (hl2 > 3.25) {
        L->nonsti = 0;
        if (++L->iasti >= 15) {
          L->stiff = 1; r->stiff_switches++; L->iasti = 0; L->slow_stiff = 0; L->h_explicit = h; L->jac_ok = 0;
          L->stiff_paid = 0;
        }
      } else if (++L->nonsti >= 6) L->iasti = 0;
    }
  }
  r->steps++;
  if (d->kind == 1) r->stiff_steps++;
  t = (L->clipped ? T : t + h);
  if (r->n_sched > 0 && L->knot_next < r->n_knots && fabs(t - r->knot_t[L->knot_next]) <= 1e-14 * dmax(1.0, fabs(t)))
    t = r->knot_t[L->knot_next];
  L->t = t;
  /* y <- y1 and k1 <- k7 (FSAL, both methods), the switching outputs sb0 <- sb1: by swapping
     the arrays (their other halves are written before they are read again) */
  L->y = y1; L->y1 = y;
  double *kt = k[1]; k[1] = k[7]; k[7] = kt;
  double *st0 = L->sb0; L->sb0 = L->sb1; L->sb1 = st0;
  if (L->vec_tail) L->col = COL_NEXT;
  if (st != ST_OK) { L->st = st; lane_close(L); return 0; }
  r->t_stop = t;
  st = L->vec_tail && L->y1_in_bounds ? ST_OK : check_states(c, L->y);
  if (st != ST_OK) { L->st = st; lane_close(L); return 0; }
  /* PI control (Hairer's dopri5, beta = 0.04) or elementary control for the 4(3) Rosenbrock pair */
  double fac;
  if (d->kind == 0) {
    double lg;
    if (L->vec_tail) { lg = L->pi_lg; fac = L->pi_fac; }  /* (the vector step's, for all lanes at once) */
    else pi_control(errn, L->log_facold, &lg, &fac);
    fac = dmax(0.1, dmin(5.0, fac / 0.9));
    hnew = h / fac;
    L->log_facold = lg > LOG_ERR_FLOOR ? lg : LOG_ERR_FLOOR;
  } else {
    fac = 0.9 * pow(dmax(errn, 1e-10), -0.25);
    hnew = h * dmin(5.0, dmax(0.2, fac));
  }
  if (L->last_rejected && hnew > h) hnew = h;
  L->last_rejected = 0;
  if (L->limited || L->clipped || L->h_keep > 0) hnew = dmax(hnew, L->hctrl);
  L->h_keep = 0;  /* resume the controller's step after a layer */
  if (hnew > L->hmax) hnew = L->hmax;
  /* back from the implicit method when its steps are no longer than the explicit ones */
  if (L->stiff && r->stiff_mode == 1) {
    if (h < STIFF_GAIN * L->h_explicit) L->slow_stiff++; else { L->slow_stiff = 0; L->stiff_paid = 1; }
    if (L->slow_stiff >= STIFF_SLOW) {
      L->backoff = L->stiff_paid ? 0 : (L->backoff < STIFF_BACKOFF_MAX ? L->backoff + 1 : L->backoff);
      L->stiff = 0; L->slow_stiff = 0; L->quiet_until = r->steps + ((long)STIFF_QUIET << L->backoff);
      L->log_facold = LOG_ERR_FLOOR;
      hnew = dmin(hnew, L->h_explicit);
    }
  }
  L->h = hnew;
  if (r->n_samples_done >= r->n_samples && t >= T) { lane_close(L); return 0; }
  return 1;
}

/* how many lanes nlg_run_batch advances at once: the lane right-hand side's width (1 when the
 * right-hand side is CasADi's, i.e. not emitted) */
int nlg_batch_lanes(void) {
  int nl = nlg_rhs_emitted ? nlg_rhs_lanes_n : 1;
  return nl < 1 ? 1 : nl > NLG_MAX_LANES ? NLG_MAX_LANES : nl;
}

/* open runs from the queue into lanes[slot] until one needs a step; 0 when the queue is empty */
static int refill(lane_t *lanes, int slot, nlg_run_t *runs, long count, long *next, const double *x0,
                  const double *p) {
  while (*next < count) {
    long j = (*next)++;
    nlg_run_t *r = &runs[j];
    if (lane_open(&lanes[slot], r, x0 + j * (long)r->n, p + j * (long)r->np) && lane_head(&lanes[slot])) return 1;
  }
  return 0;
}

/* count runs (each with its own settings, samples and results), x0 [count n], p [count np]:
 * advanced nlg_batch_lanes() at a time, a finished lane refilled from the queue in order.
 * Every run's result equals nlg_run's for it. Returns the number of runs finished (count). */
long nlg_run_batch(nlg_run_t *runs, long count, const double *x0, const double *p) {
  lane_t lanes[NLG_MAX_LANES];
  int live[NLG_MAX_LANES], idx[NLG_MAX_LANES];
  int width = nlg_batch_lanes(), nl = width, s, m;
  long next = 0;
  if (count <= 0) return 0;
  if (nl > count) nl = (int)count;  /* slots in use; the vectors keep the full width */
  vec_t v, *vp = NULL;
  memset(&v, 0, sizeof v);
  int n = runs[0].n;
  for (long j = 1; j < count; j++)
    if (runs[j].n != n) nl = 1;  /* not one model's runs: no shared vectors */
  if (nl >= NLG_VECTOR_MIN && width == NLG_LANES && vec_init(&v, n, (int)q_sparsity_out(0)[0])) vp = &v;
  for (s = 0; s < nl; s++) live[s] = refill(lanes, s, runs, count, &next, x0, p);
  for (;;) {
    for (s = 0, m = 0; s < nl; s++) if (live[s] && !lanes[s].stiff) idx[m++] = s;
    if (m) dp_stages(lanes, idx, m, vp);
    int any = 0;
    for (s = 0; s < nl; s++) {
      if (!live[s]) continue;
      if (lanes[s].stiff) ros4_attempt(&lanes[s]);
      if (!(lane_tail(&lanes[s]) && lane_head(&lanes[s]))) live[s] = refill(lanes, s, runs, count, &next, x0, p);
      any |= live[s];
    }
    if (!any) break;
  }
  free(v.mem);
  return count;
}

/* One whole run. x0 [n], p [np]. Returns r->status. */
int nlg_run(nlg_run_t *r, const double *x0, const double *p) {
  lane_t L;
  if (lane_open(&L, r, x0, p) && lane_head(&L)) {
    for (;;) {
      if (L.stiff) ros4_attempt(&L);
      else dp_stages(&L, (int[]){0}, 1, NULL);
      if (!(lane_tail(&L) && lane_head(&L))) break;
    }
  }
  return r->status;
}

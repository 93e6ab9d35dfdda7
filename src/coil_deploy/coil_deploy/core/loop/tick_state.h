/* The state of the compiled control tick (tick_kernel.c), one struct for the whole loop.
 *
 * This header is the one definition of the layout: core/loop/compiled.py reads it to build
 * the matching ctypes structures (every field a double, an int64_t or a struct below,
 * with fixed array sizes), so Python and C cannot disagree on it. Names follow the Python
 * objects they mirror (steps.py, supervisor.py, storage.py, sensor_checks.py, physics.py).
 */
#include <stdint.h>

#define MAX_EDGES 32        /* wall polygon edges */
#define MAX_COEF 8          /* centre-line polynomial coefficients */
#define PENDING 16          /* sensor samples taken but not yet published (latency) */
#define RING 8              /* newest published samples per sensor (the loop's look-up) */
#define RECENT 8            /* sensor_checks.RECENT */
#define MAX_WINDOW 64       /* storage watch window (FBG samples per fit) */
#define MAX_KAPPA 33        /* storage.KAPPA_POINTS */
#define GRAD_W 64           /* (t_m, grad W) kept for (S9) */
#define WEIGHTS 8           /* cached fit weights of regular windows */
#define PUBLISHED 32        /* samples the plant publishes between two control ticks */
#define TRACE_COLS 16       /* one trace row (compiled.py TRACE_COLUMNS) */
#define MAX_TABLE 4096      /* segments of a geometric growth profile */

typedef struct {            /* catheter.Model, with the constants Python derives once */
    double q0, x0, y0, l, m, k, d, g, k_c, d_c, dl0, k_e, delta_max, xe, ye, nx, ny, q_max;
    double cos_q0, sin_q0, mgl, k_s, npx, npy;
} Model;

typedef struct {            /* FeasibleRegion: the wall's edges and the centre line */
    int64_t n_edges, n_coef;
    double edges[MAX_EDGES][5];     /* (ax, ay, ex, ey, orient) as constraints._edges */
    double coef[MAX_COEF];          /* Horner order (FeasibleRegion._coef) */
    double c0x, c0y;
} Region;

typedef struct {            /* one sensor of the plant (SensorSchedule and its queue) */
    int64_t period, latency, gap0, gap1, noisy;
    int64_t pend_n, pend_head, pend_tick[PENDING];
    double pend_v[PENDING][2];
} Sensor;

typedef struct {            /* sensor_checks.SensorStream with its StreamLimits */
    int64_t on, n_values, max_copies;
    double bound, max_jump, min_interval, timeout;
    int64_t has_stamp, has_arrival;
    double stamp, values[2], arrival;
    int64_t rec_n;                  /* recent samples, oldest first (the dict's order) */
    double rec_stamp[RECENT], rec_v[RECENT][2];
    int64_t rec_count[RECENT];
} Stream;

typedef struct {            /* storage.StorageMonitor */
    int64_t on, window, n_kappa;
    double rise_limit, target_tolerance, noise, mismatch, delay, dk;
    double kappas[MAX_KAPPA], half[MAX_KAPPA];
    int64_t smp_n;                  /* samples (and the columns _t, _q1, _q2), oldest first */
    double smp_t[MAX_WINDOW], smp_q1[MAX_WINDOW], smp_q2[MAX_WINDOW];
    double smp_tc[MAX_WINDOW], smp_w[MAX_WINDOW];
    int64_t gw_n;                   /* grad_w, oldest first */
    double gw_tm[GRAD_W], gw_g[GRAD_W][2];
    int64_t has_q_ref, has_prev, has_prev_tm;
    double q_ref[2], prev_t, prev_q[2], value, rise, limit, t_start, injected, s_max, prev_tm;
    double v_min[MAX_KAPPA];
    int64_t wc_n;                   /* entries of TickState.weights in use */
} Storage;

typedef struct {            /* StorageMonitor._weights: (n, round(dt, 12)) -> (c, d, off, sums);
                               append-only, so it lies outside the per-tick snapshot */
    int64_t key_n[WEIGHTS];
    double key_dt[WEIGHTS], off[WEIGHTS], sums[WEIGHTS][3];
    double c[WEIGHTS][MAX_WINDOW], d[WEIGHTS][MAX_WINDOW];
} Weights;

typedef struct {            /* a CoilGrowth (the plant's or the estimator's) */
    double t_c, m_c, injected, r_t, r_m, tau_in, rho_c;
    int64_t has_tau_in;
    /* sin(phi) of the injected length: constant_ratio's ``constant`` (n_table 0), or
       source.GrowthRatio's steps (TickState.ratio_table; Algorithm 2) */
    double ratio, delta_l, boundary_slack, warn_above;
    int64_t n_table, warned;
} Growth;

typedef struct {
    /* the run */
    int64_t python_minor;           /* sum() and hypot() of this CPython (pyfloat.h) */
    int64_t P, end_tick, progress_every;
    double h;
    int64_t fault;                  /* why the last tick was handed back (compiled.py) */
    int64_t trace_n, ended, last_k; /* trace rows written; the run ended; the last tick */
    /* plant (physics.Plant, steps.PlantStep) */
    Model pm;
    double kp[15];                  /* plant_kernel.c's parameter order */
    double x[6], w, tau[2], wdot, injection;
    int64_t tick;
    Growth pg;
    Sensor sensor[2];               /* 0: FBG, 1: fluoroscopy */
    double noise_sigma[2];
    int64_t noise_used;
    /* published since the last control tick: (k_pub, topic, stamp, values) */
    int64_t pub_n, pub_kpub[PUBLISHED], pub_topic[PUBLISHED], pub_stamp[PUBLISHED];
    double pub_v[PUBLISHED][3];
    /* the fused loop's locals (fused.py) */
    int64_t ring_n[2], ring_stamp[2][RING];
    double ring_v[2][RING][2];
    int64_t has_bends, prev_sensed;
    double bends[2], f_e, tip[2];
    /* the outputs of k - P (fused.py ``published``) */
    int64_t has_growth, has_injection, has_torque, has_tip_target, has_joint_targets,
        has_force, has_wdot, has_delta_w;
    double out_growth[4], out_injection, out_torque[2], out_tip_target[2],
        out_joint_targets[2], out_force[3], out_wdot, out_delta_w;
    /* operator (OperatorStep) */
    double op_rate;
    int64_t op_start, op_stop;
    /* growth estimator (GrowthStep) */
    Growth eg;
    int64_t has_last_tick, last_tick;
    /* joint controller (JointStep, JointController) */
    Model jm;
    double j_f_star, j_t_c0, j_last_tau[2];
    int64_t j_has_bends, j_has_w, j_last_level, j_diag_every, j_has_command;
    double j_bends[2], j_w;
    double jc_tau[2], jc_target[2], jc_q_star[2], jc_fe, jc_u[2];
    double jc_ik[6];                /* q1, q2, reachable, in_range, cos_argument, distance */
    /* base controller (BaseStep, BaseController) */
    Model bm;
    Region br;
    double b_beta, b_epsilon, b_start_time, b_tolerance, b_last_wdot, b_w;
    int64_t b_enabled, b_has_w, b_has_command, bc_iterations;
    double bc_wdot, bc_delta_w;
    /* supervisor (SupervisorStep, Supervisor) */
    Model sm;
    Region sr;
    double s_f_star, s_f_max, s_margin, s_bend_tolerance, s_t_c0;
    double s_max_torque, s_max_speed, s_max_injection;
    int64_t s_break_on_unreachable, s_enforce_region, s_target_was_feasible;
    Stream stream[2];
    Storage storage;
    int64_t li_has, li_n_commands;  /* last_inputs (SupervisorInputs) */
    double li_t, li_bends[2], li_w, li_t_c, li_force, li_commands[4];
    /* not in the per-tick snapshot (the fields above are): */
    Weights weights;
    double ratio_table[2][MAX_TABLE];   /* sin(phi) per segment: plant, estimator */
} TickState;

/* A real-time harness for an exported flexjoint controller (docs/export.md).
 *
 * The exported law (flexjoint_arm.h, `flexjoint export SCENARIO --format c --name arm`) runs at a
 * fixed control period against the exported plant (flexjoint_arm_plant.h): each period it
 * measures the plant's state, evaluates the reference and the law's step, and holds the input
 * while the plant advances by RK4 steps of the scenario's dt. It times every control call
 * (reference + step) and prints min, median, p99 and max over the run.
 *
 *   ./harness [--calls N] [--substeps S] [--rate HZ]
 *
 *   --calls N     control periods to run (default 1000000)
 *   --substeps S  plant RK4 steps of FLEXJOINT_ARM_PLANT_DT per control period (default 1)
 *   --rate HZ     pace the periods on the wall clock at HZ (absolute deadlines, clock_nanosleep)
 *                 and report overruns; 0 (default) runs free, as fast as the machine goes
 *
 * Output (one line each): the timings, the final time and state (%.17g, q then q', theta,
 * theta'), the largest tracking error at the control instants and the end, and with --rate the deadline statistics.
 */
#define _POSIX_C_SOURCE 200809L

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "flexjoint_arm.h"
#include "flexjoint_arm_plant.h"

#define N FLEXJOINT_ARM_N
#define NX FLEXJOINT_ARM_PLANT_NX

static double now_ns(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec * 1e9 + (double)ts.tv_nsec;
}

static int by_value(const void *a, const void *b)
{
    const double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

int main(int argc, char **argv)
{
    long calls = 1000000, substeps = 1;
    double rate = 0.0;
    for (int k = 1; k < argc; ++k) {
        if (!strcmp(argv[k], "--calls") && k + 1 < argc) calls = atol(argv[++k]);
        else if (!strcmp(argv[k], "--substeps") && k + 1 < argc) substeps = atol(argv[++k]);
        else if (!strcmp(argv[k], "--rate") && k + 1 < argc) rate = atof(argv[++k]);
        else {
            fprintf(stderr, "usage: %s [--calls N] [--substeps S] [--rate HZ]\n", argv[0]);
            return 2;
        }
    }
    if (calls < 1 || substeps < 1 || rate < 0.0) {
        fprintf(stderr, "harness: --calls and --substeps must be >= 1, --rate >= 0\n");
        return 2;
    }

    /* parameters, plant state and controller state: set up once, outside the loop */
    static flexjoint_arm_params law;
    static flexjoint_arm_plant_params plant;
    flexjoint_arm_state s;
    double x[NX], y[FLEXJOINT_ARM_NY], ref[FLEXJOINT_ARM_NREF], u[N], phi[N] = {0};
    flexjoint_arm_default_params(&law);
    flexjoint_arm_plant_default_params(&plant);
    flexjoint_arm_init(&law, &s);
    flexjoint_arm_plant_initial_state(&plant, x);

    const double dt = FLEXJOINT_ARM_PLANT_DT, period = dt * (double)substeps;
    double *spent = malloc((size_t)calls * sizeof(double));
    if (!spent) {
        fprintf(stderr, "harness: cannot hold %ld timings\n", calls);
        return 1;
    }
    double max_error = 0.0, late_max = 0.0;
    long overruns = 0, step = 0;
    struct timespec deadline;
    clock_gettime(CLOCK_MONOTONIC, &deadline);
    const long period_ns = rate > 0.0 ? (long)llround(1e9 / rate) : 0;

    for (long k = 0; k < calls; ++k) {
        const double t = (double)step * dt;
        for (int i = 0; i < FLEXJOINT_ARM_NY; ++i) y[i] = x[i];  /* the measurement: the plant's state */
        const double start = now_ns();
        flexjoint_arm_reference(t, &law, ref);
        flexjoint_arm_step(t, y, ref, &law, &s, period, u);
        spent[k] = now_ns() - start;
        for (int i = 0; i < N; ++i) max_error = fmax(max_error, fabs(ref[i] - x[i]));
        for (long j = 0; j < substeps; ++j, ++step)
            flexjoint_arm_plant_step((double)step * dt, x, u, phi, &plant, dt);
        if (period_ns) {
            deadline.tv_nsec += period_ns;
            while (deadline.tv_nsec >= 1000000000L) { deadline.tv_nsec -= 1000000000L; deadline.tv_sec += 1; }
            struct timespec here;
            clock_gettime(CLOCK_MONOTONIC, &here);
            const double late = (double)(here.tv_sec - deadline.tv_sec) * 1e9 + (double)(here.tv_nsec - deadline.tv_nsec);
            if (late > 0.0) { overruns += 1; late_max = fmax(late_max, late); }
            else clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &deadline, NULL);
        }
        if (!isfinite(x[0])) {
            fprintf(stderr, "harness: the state is not finite at t = %.6g s\n", t);
            free(spent);
            return 3;
        }
    }

    flexjoint_arm_reference((double)step * dt, &law, ref);  /* the error at the final state too */
    for (int i = 0; i < N; ++i) max_error = fmax(max_error, fabs(ref[i] - x[i]));
    qsort(spent, (size_t)calls, sizeof(double), by_value);
    const long p99 = (long)ceil(0.99 * (double)calls) - 1;
    printf("law: %ld calls, per call (reference + step) min %.0f ns, median %.0f ns, p99 %.0f ns, max %.0f ns\n",
           calls, spent[0], spent[calls / 2], spent[p99 < 0 ? 0 : p99], spent[calls - 1]);
    printf("final: t %.17g x", (double)step * dt);
    for (int i = 0; i < NX; ++i) printf(" %.17g", x[i]);
    printf("\nmax |e|: %.17g rad\n", max_error);
    if (period_ns)
        printf("deadlines: %ld of %ld periods of %.6g ms overran, by at most %.1f us\n", overruns, calls,
               1e-6 * (double)period_ns, 1e-3 * late_max);
    free(spent);
    return 0;
}

/* examples/loop.c — a plain fixed-rate loop around the exported ${top} controller.
 *
 * One thread, absolute deadlines (clock_nanosleep with TIMER_ABSTIME), so the period does not
 * drift with the step's own time; each period: read y(k−1), u(k) = wb_${top}_step(…), write u(k).
 * The stage below is a stand-in (${stage_what}): replace read_sensor_um() and write_command_v()
 * with your ADC and DAC. On a general-purpose OS, run it under a real-time scheduling policy
 * (chrt -f 80 ./loop) and expect deadline misses at high rates; the loop counts them.
 *
 * Build, from this folder:  cc -std=c99 -O2 -I.. loop.c ${sources} -lm -o loop
 * Run:                      ./loop [seconds=1] [paced=1]   (paced=0: as fast as it goes)
 * It prints the RMS tracking error of the stand-in stage and the worst step time.
 */
#define _POSIX_C_SOURCE 200112L
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include "wb_${top}.h"

#define RATE_HZ ${rate_hz}
#define REST_COMMAND_V ${rest_u}     /* the plant's command at rest */
#define REST_DISPLACEMENT_UM ${rest_y}
#define REF_LO_UM ${ref_lo}          /* the verification trial's reference span */
#define REF_HI_UM ${ref_hi}
#define REF_HZ 10.0

${stage}

static double now_s(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

/* the reference the sample after period k should reach: a sine over the trial's span, raised
 * from rest over its first period */
static wb_real reference_um(long k)
{
    const double pi = 3.14159265358979323846, t = (double)(k + 1) / RATE_HZ;
    double mid = 0.5 * (REF_LO_UM + REF_HI_UM), half = 0.5 * (REF_HI_UM - REF_LO_UM);
    double r = mid - half * cos(2.0 * pi * REF_HZ * t);
    double w = t * REF_HZ < 1.0 ? t * REF_HZ : 1.0;
    return (wb_real)(REST_DISPLACEMENT_UM + w * (r - REST_DISPLACEMENT_UM));
}

static wb_${top} controller;  /* static: no allocation, no large stack frame */

int main(int argc, char **argv)
{
    const long n = (long)((argc > 1 ? atof(argv[1]) : 1.0) * RATE_HZ);
    const int paced = argc > 2 ? atoi(argv[2]) : 1;
    const long period_ns = (long)(1e9 / RATE_HZ + 0.5);
    struct timespec next;
    wb_real preview[WB_${TOP}_PREVIEW], y, u;
    double sq = 0.0, worst = 0.0, t0, dt;
    long k, j, misses = 0;
    stage_reset();
    y = read_sensor_um();
    wb_${top}_reset(&controller, y, (wb_real)REST_COMMAND_V);
    clock_gettime(CLOCK_MONOTONIC, &next);
    for (k = 0; k < n; ++k) {
        t0 = now_s();
        for (j = 0; j < WB_${TOP}_PREVIEW; ++j)
            preview[j] = reference_um(k + j);
        u = wb_${top}_step(&controller, preview, y);
        dt = now_s() - t0;
        worst = dt > worst ? dt : worst;
        write_command_v(u);
        y = read_sensor_um();
        sq += (double)(y - preview[0]) * (double)(y - preview[0]);
        if (!paced)
            continue;
        next.tv_nsec += period_ns;
        while (next.tv_nsec >= 1000000000L) {
            next.tv_nsec -= 1000000000L;
            next.tv_sec += 1;
        }
        if (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &next, NULL) != 0 || now_s() > t0
            + 2.0 / RATE_HZ)
            misses += 1;
    }
    printf("steps %ld  rms_um %.6g  worst_step_us %.3g  deadline_misses %ld\n", n,
           sqrt(sq / (double)(n > 0 ? n : 1)), 1e6 * worst, misses);
    return 0;
}

/* examples/free_run.c — the exported model run free on a command record: reads one command
 * [V] per line on stdin, writes the model's displacement [um] per line on stdout. The first
 * WB_NA lines carry "command displacement" (the measured samples the run starts from).
 *
 * Build, from this folder:  cc -std=c99 -O2 -I.. free_run.c ../wb_narmax.c -lm -o free_run
 * Run:                      ./free_run < record.txt > predicted.txt
 */
#include <stdio.h>
#include "wb_narmax.h"

int main(void)
{
    wb_narmax_run run;
    wb_real y0[WB_NA_N], u0[WB_NA_N];
    double u, y;
    int i;
    for (i = 0; i < WB_NA; ++i) {
        if (scanf("%lf %lf", &u, &y) != 2) {
            fprintf(stderr, "free_run: line %d: expected \"command displacement\"\n", i + 1);
            return 2;
        }
        u0[i] = (wb_real)u;
        y0[i] = (wb_real)y;
        printf("%.17g\n", y);
    }
    if (WB_NA == 0) {
        if (scanf("%lf", &u) != 1)
            return 0;
        u0[0] = (wb_real)u;
        wb_narmax_start(&run, y0, u0);
        printf("%.17g\n", (double)wb_narmax_free_step(&run, (wb_real)u));
    } else {
        wb_narmax_start(&run, y0, u0);
    }
    while (scanf("%lf", &u) == 1)
        printf("%.17g\n", (double)wb_narmax_free_step(&run, (wb_real)u));
    return 0;
}

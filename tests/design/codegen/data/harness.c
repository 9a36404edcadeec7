/* Test harness for the generated controller: replays samples read from stdin.
 * Input lines: position speed torque reference_position reference_speed desired_torque (hex
 * floats, %la); output lines: command then the state, hex floats. With argv[1] = "bench" and
 * argv[2] = N, times N steps instead and prints nanoseconds per step. */
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include "fimp_controller.h"

int main(int argc, char **argv)
{
    fimp_state s;
    double v[6];
    int k, engaged = 0;
    if (argc > 1 && strcmp(argv[1], "bench") == 0) {
        long n = argc > 2 ? atol(argv[2]) : 1000000L, i;
        struct timespec t0, t1;
        volatile double sink = 0.0;
        fimp_init(&s, 0);
        clock_gettime(CLOCK_MONOTONIC, &t0);
        for (i = 0; i < n; ++i) {
            double x = 0.1 + 1e-4 * (double)(i % 1000);
            sink += fimp_step(&s, x, 0.01, 0.05 + 1e-5 * (double)(i % 7), 0.12, 0.0, 0.05);
        }
        clock_gettime(CLOCK_MONOTONIC, &t1);
        printf("%.3f\n", ((t1.tv_sec - t0.tv_sec) * 1e9 + (t1.tv_nsec - t0.tv_nsec)) / (double)n);
        return sink == 12345.678 ? 1 : 0;
    }
    if (argc > 1 && strcmp(argv[1], "engaged") == 0) engaged = 1;
    fimp_init(&s, engaged);
    while (scanf("%la %la %la %la %la %la", &v[0], &v[1], &v[2], &v[3], &v[4], &v[5]) == 6) {
        double u = fimp_step(&s, v[0], v[1], v[2], v[3], v[4], v[5]);
        printf("%a", u);
        for (k = 0; k < FIMP_N_STATE; ++k) printf(" %a", s.c[k]);
        printf("\n");
    }
    return 0;
}

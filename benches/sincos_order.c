/* What the order of the arguments costs the platform's sincos: the same 6.4 M angles drawn
 * uniformly from [0, 2 pi), called as drawn, sorted in groups of 32 (the angles of one
 * eight-lane group's four Box-Muller pairs) and bucketed by the function's argument ranges.
 *
 * Build and run:  cc -O2 -o sincos_order benches/sincos_order.c -lm && ./sincos_order
 */
#define _GNU_SOURCE
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

enum { GROUP = 32, GROUPS = 200000 };

static double cpu_now(void) {
    struct timespec t;
    clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &t);
    return t.tv_sec + t.tv_nsec * 1e-9;
}

static int by_value(const void *a, const void *b) {
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

int main(void) {
    const int n = GROUP * GROUPS;
    double *drawn = malloc(sizeof(double) * n), *sorted = malloc(sizeof(double) * n);
    /* glibc's range limits below 2 pi, and the quadrants. */
    const double edge[5] = {0.855469, 1.5707963267948966, 2.426265, 3.141592653589793,
                            4.71238898038469};
    double s, c, acc = 0.0, so[GROUP], co[GROUP];
    srand(1);
    for (int i = 0; i < n; i++) {
        drawn[i] = sorted[i] = 6.283185307179586 * (rand() / (RAND_MAX + 1.0));
    }
    for (int g = 0; g < GROUPS; g++) {
        qsort(sorted + g * GROUP, GROUP, sizeof(double), by_value);
    }
    for (int rep = 0; rep < 3; rep++) {
        double t0 = cpu_now();
        for (int i = 0; i < n; i++) {
            sincos(drawn[i], &s, &c);
            acc += s + c;
        }
        double t1 = cpu_now();
        for (int i = 0; i < n; i++) {
            sincos(sorted[i], &s, &c);
            acc += s + c;
        }
        double t2 = cpu_now();
        for (int g = 0; g < GROUPS; g++) {
            const double *v = drawn + g * GROUP;
            int bucket[GROUP], start[7] = {0}, order[GROUP];
            for (int i = 0; i < GROUP; i++) {
                int k = 0;
                for (int e = 0; e < 5; e++) {
                    k += v[i] >= edge[e];
                }
                bucket[i] = k;
                start[k + 1]++;
            }
            for (int k = 1; k < 7; k++) {
                start[k] += start[k - 1];
            }
            for (int i = 0; i < GROUP; i++) {
                order[start[bucket[i]]++] = i;
            }
            for (int i = 0; i < GROUP; i++) {
                sincos(v[order[i]], &so[order[i]], &co[order[i]]);
            }
            for (int i = 0; i < GROUP; i++) {
                acc += so[i] + co[i];
            }
        }
        double t3 = cpu_now();
        printf("ns per sincos: as drawn %.1f, sorted in groups of %d %.1f, bucketed %.1f (%g)\n",
               (t1 - t0) / n * 1e9, GROUP, (t2 - t1) / n * 1e9, (t3 - t2) / n * 1e9, acc);
    }
    free(drawn);
    free(sorted);
    return 0;
}

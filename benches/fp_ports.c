/* How many independent scalar floating-point operations the core issues per ns: additions
 * alone, multiplications alone, the two interleaved (half each) and FMAs, 14 independent chains
 * each (more than latency x ports needs). A CPU whose additions and multiplications go to
 * separate pairs of ports issues the interleaved mix at about twice the rate of either alone;
 * one whose FP operations share two ports does not. Five rounds of each, 280 M operations per
 * measurement. x86-64 with AVX2 and FMA.
 *
 * Build and run:  cc -O2 -o fp_ports benches/fp_ports.c && ./fp_ports
 */
#include <stdio.h>
#include <time.h>

enum { ROUNDS = 5, KINDS = 4 };
static const long ITERS = 20000000L; /* 14 operations each */

static double wall_now(void) {
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return t.tv_sec + t.tv_nsec * 1e-9;
}

/* Every register the blocks use, zeroed once before the loop: the operands xmm14 and xmm15 and
 * the 14 chains stay zeros (no subnormals, no overflow); between the blocks the loop touches
 * only general registers. */
#define ZERO_ALL \
    "vxorpd %%xmm0, %%xmm0, %%xmm0\n" \
    "vxorpd %%xmm1, %%xmm1, %%xmm1\n" \
    "vxorpd %%xmm2, %%xmm2, %%xmm2\n" \
    "vxorpd %%xmm3, %%xmm3, %%xmm3\n" \
    "vxorpd %%xmm4, %%xmm4, %%xmm4\n" \
    "vxorpd %%xmm5, %%xmm5, %%xmm5\n" \
    "vxorpd %%xmm6, %%xmm6, %%xmm6\n" \
    "vxorpd %%xmm7, %%xmm7, %%xmm7\n" \
    "vxorpd %%xmm8, %%xmm8, %%xmm8\n" \
    "vxorpd %%xmm9, %%xmm9, %%xmm9\n" \
    "vxorpd %%xmm10, %%xmm10, %%xmm10\n" \
    "vxorpd %%xmm11, %%xmm11, %%xmm11\n" \
    "vxorpd %%xmm12, %%xmm12, %%xmm12\n" \
    "vxorpd %%xmm13, %%xmm13, %%xmm13\n" \
    "vxorpd %%xmm14, %%xmm14, %%xmm14\n" \
    "vxorpd %%xmm15, %%xmm15, %%xmm15\n" \
    ""
/* Seven chains each, as additions or as multiplications: those of xmm0-6 (_LO) and those of
 * xmm7-13 (_HI). */
#define ADD_LO \
    "vaddsd %%xmm15, %%xmm0, %%xmm0\n" \
    "vaddsd %%xmm15, %%xmm1, %%xmm1\n" \
    "vaddsd %%xmm15, %%xmm2, %%xmm2\n" \
    "vaddsd %%xmm15, %%xmm3, %%xmm3\n" \
    "vaddsd %%xmm15, %%xmm4, %%xmm4\n" \
    "vaddsd %%xmm15, %%xmm5, %%xmm5\n" \
    "vaddsd %%xmm15, %%xmm6, %%xmm6\n" \
    ""
#define ADD_HI \
    "vaddsd %%xmm15, %%xmm7, %%xmm7\n" \
    "vaddsd %%xmm15, %%xmm8, %%xmm8\n" \
    "vaddsd %%xmm15, %%xmm9, %%xmm9\n" \
    "vaddsd %%xmm15, %%xmm10, %%xmm10\n" \
    "vaddsd %%xmm15, %%xmm11, %%xmm11\n" \
    "vaddsd %%xmm15, %%xmm12, %%xmm12\n" \
    "vaddsd %%xmm15, %%xmm13, %%xmm13\n" \
    ""
#define MUL_LO \
    "vmulsd %%xmm14, %%xmm0, %%xmm0\n" \
    "vmulsd %%xmm14, %%xmm1, %%xmm1\n" \
    "vmulsd %%xmm14, %%xmm2, %%xmm2\n" \
    "vmulsd %%xmm14, %%xmm3, %%xmm3\n" \
    "vmulsd %%xmm14, %%xmm4, %%xmm4\n" \
    "vmulsd %%xmm14, %%xmm5, %%xmm5\n" \
    "vmulsd %%xmm14, %%xmm6, %%xmm6\n" \
    ""
#define MUL_HI \
    "vmulsd %%xmm14, %%xmm7, %%xmm7\n" \
    "vmulsd %%xmm14, %%xmm8, %%xmm8\n" \
    "vmulsd %%xmm14, %%xmm9, %%xmm9\n" \
    "vmulsd %%xmm14, %%xmm10, %%xmm10\n" \
    "vmulsd %%xmm14, %%xmm11, %%xmm11\n" \
    "vmulsd %%xmm14, %%xmm12, %%xmm12\n" \
    "vmulsd %%xmm14, %%xmm13, %%xmm13\n" \
    ""
#define FMA_ALL \
    "vfmadd231sd %%xmm15, %%xmm14, %%xmm0\n" \
    "vfmadd231sd %%xmm15, %%xmm14, %%xmm1\n" \
    "vfmadd231sd %%xmm15, %%xmm14, %%xmm2\n" \
    "vfmadd231sd %%xmm15, %%xmm14, %%xmm3\n" \
    "vfmadd231sd %%xmm15, %%xmm14, %%xmm4\n" \
    "vfmadd231sd %%xmm15, %%xmm14, %%xmm5\n" \
    "vfmadd231sd %%xmm15, %%xmm14, %%xmm6\n" \
    "vfmadd231sd %%xmm15, %%xmm14, %%xmm7\n" \
    "vfmadd231sd %%xmm15, %%xmm14, %%xmm8\n" \
    "vfmadd231sd %%xmm15, %%xmm14, %%xmm9\n" \
    "vfmadd231sd %%xmm15, %%xmm14, %%xmm10\n" \
    "vfmadd231sd %%xmm15, %%xmm14, %%xmm11\n" \
    "vfmadd231sd %%xmm15, %%xmm14, %%xmm12\n" \
    "vfmadd231sd %%xmm15, %%xmm14, %%xmm13\n" \
    ""
#define CLOBBERS \
    "xmm0", "xmm1", "xmm2", "xmm3", "xmm4", "xmm5", "xmm6", "xmm7", "xmm8", "xmm9", "xmm10", \
        "xmm11", "xmm12", "xmm13", "xmm14", "xmm15"

/* Operations per ns of `kind`: 0 additions, 1 multiplications, 2 both, 3 FMAs. */
static double rate(int kind) {
    double t0 = wall_now();
    __asm__ volatile(ZERO_ALL ::: CLOBBERS);
    for (long i = 0; i < ITERS; i++) {
        if (kind == 0)
            __asm__ volatile(ADD_LO ADD_HI ::: CLOBBERS);
        else if (kind == 1)
            __asm__ volatile(MUL_LO MUL_HI ::: CLOBBERS);
        else if (kind == 2)
            __asm__ volatile(ADD_LO MUL_HI ::: CLOBBERS);
        else
            __asm__ volatile(FMA_ALL ::: CLOBBERS);
    }
    return 14.0 * ITERS / (wall_now() - t0) / 1e9;
}

int main(void) {
    static const char *names[KINDS] = {"vaddsd", "vmulsd", "vaddsd + vmulsd", "vfmadd231sd"};
    double r[KINDS][ROUNDS];
    for (int j = 0; j < ROUNDS; j++)
        for (int k = 0; k < KINDS; k++) r[k][j] = rate(k);
    for (int k = 0; k < KINDS; k++) {
        printf("%-16s", names[k]);
        for (int j = 0; j < ROUNDS; j++) printf(" %6.2f", r[k][j]);
        printf("  per ns\n");
    }
    return 0;
}

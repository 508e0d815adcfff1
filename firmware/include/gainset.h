/*
 * gainset.h - what the loop needs of a gain set (contract/gainset.py: GainSet), as integers.
 *
 * The document's float fields (y_lsb, u_lsb) are edge conversions and never reach
 * the chip; neither do the checksum and the design record.
 */
#ifndef FW_GAINSET_H
#define FW_GAINSET_H

#include <stdint.h>

#ifndef N_MAX
#define N_MAX 4                 /* largest plant order the arrays hold (make N_MAX=...) */
#endif

typedef struct {
    /* bytes first, then the int32 scalars, then the arrays: the M0 reaches the small fields with
     * short immediate offsets (232 B less code than arrays first); sizeof is unchanged */
    uint8_t node;               /* 1..127 */
    uint8_t n;                  /* plant order 1..N_MAX */
    uint8_t sA, sB, sC, sF, sK; /* coefficient Q-formats 0..30 */
    uint8_t sX;                 /* Q-format of the state estimate 0..24 */
    uint8_t sU;                 /* Q-format of the output accumulator 0..24 */
    uint8_t adc_bits;           /* 2..16 */
    uint8_t dac_bits;           /* 2..16 */
    int32_t adc_zero;           /* ADC count of y = 0 */
    int32_t dac_zero;           /* DAC count of u = 0 */
    int32_t u_min;              /* output limits, absolute DAC counts */
    int32_t u_max;
    int32_t u_safe;             /* safe output, absolute DAC counts */
    uint64_t version;           /* 1 .. 2^63 - 1, strictly increasing per node */
    int32_t A[N_MAX * N_MAX];   /* Q sA, row-major n x n packed (row stride n, as in the document) */
    int32_t B[N_MAX];           /* Q sB, state counts per DAC count */
    int32_t C[N_MAX];           /* Q sC */
    int32_t F[N_MAX];           /* Q sF, observer gain (3.4) */
    int32_t K[N_MAX + 1];       /* Q sK, K1 integral then K2..K(n+1) (2.12) */
} gainset_t;

#endif

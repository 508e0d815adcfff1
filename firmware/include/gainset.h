/*
 * gainset.h - what the loop needs of a gain set (contract/gainset.py: GainSet), as integers.
 *
 * The document's float fields (y_lsb, u_lsb) are edge conversions and never reach
 * the chip; neither do the checksum and the design record.
 *
 * The struct is the gain-set image itself (contract/gainset_image.py, LAYOUT; gsimage.h checks
 * every offset against it): the SDO receiver (src/sdo.c) writes image byte k at byte k of the
 * staging gainset_t (the image's CRC-32 after the coefficients, in q's unused tail or cut at the
 * struct's end, never read). So the coefficients are packed as the image packs them for the
 * set's own n: B, C, F (n each), K (n + 1), then A (n x n, row-major), one after the other in q;
 * each vector starts at a multiple of n and A at 4n + 1 (gs_C, gs_F, gs_A), so no multiply finds
 * them (the loop's one multiply per product stays the trace's count). Multi-byte members are
 * little-endian in the image, as they are in memory on both targets (x86-64 and the Cortex-M0).
 */
#ifndef FW_GAINSET_H
#define FW_GAINSET_H

#include <stdint.h>

#ifndef N_MAX
#define N_MAX 4                 /* largest plant order the arrays hold (make N_MAX=...) */
#endif

#define GS_Q_MAX (N_MAX * N_MAX + 4 * N_MAX + 1)     /* coefficients of a set of order N_MAX */

typedef struct {                /* the receiver head of every image (gain set and set-point) */
    uint8_t format;             /* image format (GSIMAGE_FORMAT) */
    uint8_t flags;              /* bit 0: apply_at holds the boundary; bits 1..7: 0 */
    uint16_t apply_at;          /* the sample (mod 65536) first computed with it */
} gs_head_t;

typedef struct {
    /* bytes first, then the scalars, then the coefficients: the M0 reaches the small fields with
     * short immediate offsets */
    gs_head_t head;             /* the image's receiver head: the download's, never read by the loop */
    uint8_t node;               /* 1..127 */
    uint8_t n;                  /* plant order 1..N_MAX */
    uint8_t sA, sB, sC, sF, sK; /* coefficient Q-formats 0..30 */
    uint8_t sX;                 /* Q-format of the state estimate 0..24 */
    uint8_t sU;                 /* Q-format of the output accumulator 0..24 */
    uint8_t adc_bits;           /* 2..16 */
    uint8_t dac_bits;           /* 2..16 */
    uint8_t reserved;           /* 0 */
    uint64_t version;           /* 1 .. 2^63 - 1, strictly increasing per node */
    int32_t adc_zero;           /* ADC count of y = 0 */
    int32_t dac_zero;           /* DAC count of u = 0 */
    int32_t u_min;              /* output limits, absolute DAC counts */
    int32_t u_max;
    int32_t u_safe;             /* safe output, absolute DAC counts */
    int32_t q[GS_Q_MAX];        /* B Q sB (state counts per DAC count), C Q sC, F Q sF (observer gain (3.4)),
                                   K Q sK (K1 integral then K2..K(n+1), (2.12)), A Q sA: packed for n */
} gainset_t;

/* Where each block of the coefficients starts: B at q, C at q + n, F at q + 2n, K at q + 3n, A at q + 4n + 1. */
#define gs_C(g) ((g)->q + (g)->n)
#define gs_F(g) ((g)->q + 2 * (g)->n)
#define gs_A(g) ((g)->q + 4 * (g)->n + 1)

#endif

/*
 * app.h - the unit on the bus: frames in, frames out, no I/O and no clock of its own
 * (twin of local_unit/unit.py: Unit).
 *
 * A sample l opens with SYNC(l) and closes once, with one DAC frame: on a valid ADC(l)
 * the loop steps; at app_expire (its deadline, kept by the caller) or on a sensor-fault
 * ADC(l) the output is held and the model coasts. After fault_limit consecutive faulty
 * samples the unit drives its safe output (EMCY 0xFF10); the first good sample resumes
 * from it bumplessly (EMCY 0x0000, mode normal). Sample numbers only move forward.
 * Gain sets and set-points staged with app_stage / app_stage_setpoint are applied at the
 * boundary of the first sample >= apply_at; each one applied or refused leaves an ack
 * (app_take_ack), a refused gain set also an EMCY 0xFF20 at the next boundary.
 *
 * Sample numbers are the absolute numbers of local_unit modulo 2^32 (16 bits travel on
 * the bus); apply_at is compared by serial-number arithmetic, so they never run out.
 * Reason codes are contract/reasons.py: Reason; fault indices local_unit/faults.py: Fault.
 */
#ifndef FW_APP_H
#define FW_APP_H

#include <stdint.h>

#include "e2e.h"
#include "frames.h"
#include "gainset.h"
#include "loop.h"

#define APP_OUT_MAX 3           /* frames one call writes at most: EMCY 0xFF20, EMCY 0xFF10/0x0000, DAC */
#ifndef APP_STAGE_MAX
#define APP_STAGE_MAX 2         /* staged items waiting for their boundary (local_unit: STAGE_CAPACITY 8) */
#endif
#ifndef APP_ACK_MAX
#define APP_ACK_MAX 2           /* acks not taken yet (local_unit: ACK_CAPACITY 8) */
#endif
#define APP_FAULT_LIMIT_MAX 255 /* local_unit.unit.FAULT_LIMIT_MAX */
#define APP_RESYNC_SYNCS 3      /* local_unit.unit.RESYNC_SYNCS */
#define APP_MAX_DELTA 3         /* the E2E counter window with no outage (Unit's max_delta) */

/* local_unit/faults.py: Fault, the index into app_t.faults */
enum {
    APP_F_TIMEOUT = 0, APP_F_CRC = 1, APP_F_REPEATED = 2, APP_F_WRONG_SEQUENCE = 3, APP_F_LENGTH = 4,
    APP_F_FIELD = 5, APP_F_UNKNOWN_ID = 6, APP_F_LATE = 7, APP_F_SENSOR = 8, APP_F_LOST = 9,
    APP_F_BUS_ERROR = 10, APP_F_SEND_ERROR = 11, APP_F_REJECTED_GAINSET = 12, APP_F_REMOTE = 13,
    APP_FAULTS = 14
};

/* contract/frames.py: MODE_*; local_unit/staged.py: StageKind; contract/reasons.py: Reason (the ones used here) */
enum { APP_MODE_NORMAL = 0, APP_MODE_HOLD = 1, APP_MODE_SAFE = 2 };
enum { APP_STAGE_GAINSET = 1, APP_STAGE_SETPOINT = 2 };
enum { APP_R_NONE = 0, APP_R_NODE = 5, APP_R_REPLAY = 8, APP_R_IO = 9, APP_R_REJECTED = 13 };

#define APP_EMCY_NO_ERROR 0x0000u
#define APP_EMCY_SAFE_OUTPUT 0xFF10u
#define APP_EMCY_GAINSET_REJECTED 0xFF20u

#define APP_OK 0
#define APP_ERR_ARG (-1)        /* app_init: node outside 1..127 or fault_limit outside 1..255 */

typedef struct {                /* one staged item (local_unit/staged.py: Staged) */
    union {
        const gainset_t *gs;    /* APP_STAGE_GAINSET: the caller's, left unchanged until applied */
        int64_t y0_q16;         /* APP_STAGE_SETPOINT: ADC counts from adc_zero, Q16 (contract.scaling.setpoint_q) */
    } v;
    uint32_t apply_at;          /* first sample it may apply at (when has_apply_at) */
    uint8_t kind;               /* APP_STAGE_* */
    uint8_t has_apply_at;       /* 0: the next boundary */
} app_item_t;

typedef struct {                /* the answer to one staged item (local_unit/staged.py: AckRecord) */
    int64_t value;              /* applied: the version / the set-point's y0_q16; refused: the offending value or 0 */
    uint32_t sample;            /* the boundary it was applied or refused at (last_sample when the box was full) */
    uint8_t kind;               /* APP_STAGE_* */
    uint8_t reason;             /* APP_R_* (contract Reason): APP_R_NONE (0) exactly when applied (AckRecord.ok) */
} app_ack_t;

typedef struct {                /* the small fields first: Thumb-1 loads reach them with short offsets */
    uint8_t node;               /* 1..127 */
    uint8_t fault_limit;        /* consecutive faulty samples before the safe output, 1..255 */
    uint8_t consecutive;        /* consecutive faulty samples, up to fault_limit */
    uint8_t mode;               /* APP_MODE_* */
    uint8_t is_open;            /* a sample is open */
    uint8_t started;            /* a sample has closed (last_sample is valid) */
    uint8_t taken;              /* an ADC frame was taken (0: the first gives u(l-1); 0 at start, no store) */
    uint8_t resync_run;         /* past SYNCs in sequence */
    uint8_t dac_counter;        /* E2E alive counter of the DAC frames */
    uint8_t n_stage;            /* items in stage[] */
    uint8_t ack_out;            /* acks taken, mod 256: the oldest is ack[ack_out % APP_ACK_MAX] */
    uint8_t ack_in;             /* acks pushed, mod 256: ack_in - ack_out of them in ack[] */
    uint8_t adc_last;           /* E2E counter of the last ADC frame taken (0..15), E2E_NONE before one (its lost */
                                /* count is faults[APP_F_LOST]: the E2E receiver of contract.e2e, app.c) */
    uint16_t resync_s16;        /* the last past SYNC's number (a restarted producer) */
    uint32_t open_sample;       /* awaiting its ADC frame (when is_open), else the last opened (2^32 - 1: none) */
    uint32_t last_sample;       /* the last sample closed (when started) */
    int64_t y0_q16;             /* set-point in force, ADC counts from adc_zero, Q16 */
    uint32_t adc_sample;        /* sample of the last accepted ADC frame (when adc_last is a counter) */
    int32_t rejected_seen;      /* faults[APP_F_REJECTED_GAINSET] already told in an EMCY */
    int32_t ack_dropped;        /* acks lost to a full ring (saturates) */
    int32_t faults[APP_FAULTS]; /* fault counters by kind, saturating at INT32_MAX */
    loop_q31_t loop;            /* the running loop; loop.gs is the running set, NULL before the first */
    app_item_t stage[APP_STAGE_MAX];    /* staged items in arrival order */
    app_ack_t ack[APP_ACK_MAX]; /* a ring of acks not taken yet */
    gainset_t buf[2];           /* gain sets being received (app_staging) and kept while they run (last: */
                                /* app_init leaves them as they are) */
} app_t;

/*
 * Start as node with gain set gs (the caller's, unchanged while it runs; NULL: pre-operational,
 * the first gain set staged is then applied at once), set-point y0_q16 (Q16 ADC counts from
 * adc_zero) and fault_limit (1..255). APP_OK or APP_ERR_ARG (an app_t refused takes no other call: the
 * unit's frames rely on its node being 1..127).
 */
int app_init(app_t *a, uint8_t node, const gainset_t *gs, int64_t y0_q16, uint8_t fault_limit);

/* app_init on an app_t that is all zero but for its buffers already (a static one at reset): no zeroing. */
int app_start(app_t *a, uint8_t node, const gainset_t *gs, int64_t y0_q16, uint8_t fault_limit);

/* A buffer for a gain set being received: neither the running nor a staged one; NULL if both are taken. */
gainset_t *app_staging(app_t *a);

/*
 * Stage a complete gain set (kept unchanged by the caller until its ack) for the first sample
 * boundary >= apply_at (has_apply_at 0: the next). APP_R_NONE, or APP_R_REJECTED when the box
 * is full (also queued as an ack and counted, as Unit.stage does). The checks of the running
 * set (node, version, converters) are made at the boundary. gs is a checked set (sdo_check or
 * contract.gainset.parse), of an order 1..N_MAX: its order is not checked again.
 */
int app_stage(app_t *a, const gainset_t *gs, uint32_t apply_at, int has_apply_at);

/* Stage a set-point (Q16 ADC counts from adc_zero), as app_stage. */
int app_stage_setpoint(app_t *a, int64_t y0_q16, uint32_t apply_at, int has_apply_at);

/* One received frame (standard id, data frame); returns the number of frames written to out. */
int app_on_frame(app_t *a, const can_frame_t *in, can_frame_t out[APP_OUT_MAX]);

/* The open sample's deadline passed with no valid ADC frame: hold (or go safe). Frames written. */
int app_expire(app_t *a, can_frame_t out[APP_OUT_MAX]);

/* The oldest ack not taken yet into *ack; 1, or 0 if there is none. */
int app_take_ack(app_t *a, app_ack_t *ack);

/* app_take_ack without the copy: the oldest ack's slot, taken (NULL if there is none); it stays as it is
 * until the next call that may push an ack (app_stage*, app_on_frame, app_expire). */
const app_ack_t *app_next_ack(app_t *a);

/* Count a fault the edge saw (APP_F_BUS_ERROR, _REMOTE, _UNKNOWN_ID, _SEND_ERROR, _REJECTED_GAINSET). */
void app_count(app_t *a, int fault);

/* The heartbeat: boot-up (state 0) when boot is set, else operational or pre-operational. */
void app_heartbeat(const app_t *a, int boot, can_frame_t *out);

#endif

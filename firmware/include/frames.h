/*
 * frames.h - CAN frames of one control loop as data, with a strict symmetric codec
 * (twin of contract/frames.py: same identifiers, layouts and error kinds).
 *
 *   SYNC       0x080         DLC 2  sample u16
 *   EMCY       0x080 + node  DLC 8  code u16, register u8, faults u16, sample u16, mode u8
 *   ADC        0x280 + node  DLC 8  crc, counter u4 | status u4, value u16, sample u16, applied u16
 *                                   (status bit 6: bytes 6-7 carry the DAC count the I/O node applies)
 *   DAC        0x300 + node  DLC 8  crc, counter u4 | status u4, value u16, sample u16, version u16
 *   HEARTBEAT  0x700 + node  DLC 1  NMT state u8
 *
 * ADC and DAC are E2E protected (e2e.h) with data id 0xD000 | cob_id.
 */
#ifndef FW_FRAMES_H
#define FW_FRAMES_H

#include <stddef.h>
#include <stdint.h>

#define FRAME_SYNC_ID 0x080u
#define FRAME_EMCY_BASE 0x080u
#define FRAME_ADC_BASE 0x280u
#define FRAME_DAC_BASE 0x300u
#define FRAME_HEARTBEAT_BASE 0x700u
#define FRAME_DATA_ID_BASE 0xD000u
#define FRAME_NODE_MIN 1u
#define FRAME_NODE_MAX 127u

enum { FRAME_SYNC = 0, FRAME_EMCY = 1, FRAME_ADC = 2, FRAME_DAC = 3, FRAME_HEARTBEAT = 4 };

/* error kinds of contract.errors.FrameError.kind; encode reports a bad field as FIELD. Each is minus the index
 * of the fault the unit counts it as (local_unit/faults.py: Fault unknown_id 6, length 4, crc 1, field 5), so
 * that the unit counts -rc (app.c checks them against app.h's APP_F_*) */
#define FRAME_OK 0
#define FRAME_ERR_ID (-6)
#define FRAME_ERR_LENGTH (-4)
#define FRAME_ERR_CRC (-1)
#define FRAME_ERR_FIELD (-5)

/* status bits (the high nibble of byte 1, as on the wire) */
#define FRAME_ADC_OVERRANGE 0x10u
#define FRAME_ADC_SENSOR_FAULT 0x20u
#define FRAME_DAC_SAFE 0x10u
#define FRAME_DAC_HELD 0x20u
#define FRAME_DAC_SATURATED 0x40u

typedef struct {
    uint32_t id;                /* 11-bit arbitration id */
    uint8_t len;                /* 0..8 */
    uint8_t data[8] __attribute__((aligned(4)));    /* on a word boundary: can_word, can_set_words */
} can_frame_t;

/* The data as two little-endian words, bytes 0..3 and 4..7 (both targets are little-endian; data is word-aligned,
 * and may_alias makes the access defined for GCC however the bytes were written). */
typedef uint32_t __attribute__((may_alias)) can_word_t;
#define CAN_WORDS(f) ((can_word_t *)(void *)(f)->data)
#define can_word(f, k) (((const can_word_t *)(const void *)(f)->data)[k])

static inline void can_set_words(can_frame_t *f, uint32_t lo, uint32_t hi)
{
    CAN_WORDS(f)[0] = lo;
    CAN_WORDS(f)[1] = hi;
}

/* A frame of 8 data bytes: lo in bytes 0..3, hi in 4..7. */
static inline void can_put8(can_frame_t *f, uint32_t id, uint32_t lo, uint32_t hi)
{
    f->id = id;
    f->len = 8;
    can_set_words(f, lo, hi);
}

typedef struct {
    uint32_t faults;            /* EMCY: fault count (sent saturated at 65535) */
    uint16_t sample;            /* SYNC, ADC, DAC, EMCY: low 16 bits of the sample number */
    uint16_t value;             /* ADC, DAC: the converter count */
    uint16_t version;           /* DAC: low 16 bits of the gain-set version; ADC: the applied DAC count
                                   (valid when status bit 6 is set, else 0) */
    uint16_t code;              /* EMCY: emergency code */
    uint8_t kind;               /* FRAME_SYNC .. FRAME_HEARTBEAT */
    uint8_t node;               /* 1..127 (0 for SYNC) */
    uint8_t counter;            /* ADC, DAC: E2E alive counter (sent mod 16) */
    uint8_t status;             /* ADC, DAC: FRAME_ADC_* / FRAME_DAC_* bits */
    uint8_t state;              /* HEARTBEAT: NMT state 0..127 */
    uint8_t reg;                /* EMCY: error register */
    uint8_t mode;               /* EMCY: unit mode (0 normal, 1 hold, 2 safe) */
} frame_t;

/* The E2E data id of a cob id. */
uint16_t frames_data_id(uint32_t cob_id);

/* Kind (>= 0) and node of an arbitration id of this contract, else FRAME_ERR_ID. */
int frames_kind_of(uint32_t id, uint8_t *node);

/* frame -> (id, data); ADC and DAC get their counter and CRC here. FRAME_OK or FRAME_ERR_FIELD. */
int frames_encode(const frame_t *f, can_frame_t *out);

/* (id, data) -> frame; FRAME_OK or the error kind (ID, LENGTH, CRC, FIELD) contract.frames raises. */
int frames_decode(uint32_t id, const uint8_t *data, size_t len, int check_crc, frame_t *out);

/*
 * The same, one kind at a time (what frames_encode / frames_decode dispatch to), so that
 * an image links only the kinds it sends and receives. Each decoder checks the id's kind.
 */
int frames_encode_sync(const frame_t *f, can_frame_t *out);
int frames_encode_pdo(const frame_t *f, can_frame_t *out);          /* ADC or DAC */
int frames_encode_heartbeat(const frame_t *f, can_frame_t *out);
int frames_encode_emcy(const frame_t *f, can_frame_t *out);

/* The payload words of a frame from its fields (each in its range; an EMCY's faults saturated at 0xFFFF):
 * bytes 0..3 (lo) and 4..7 (hi), as the table above lays them out. A PDO's lo leaves byte 0 (the CRC's) 0. */
#define FRAME_PDO_LO(status_counter, value) ((uint32_t)(status_counter) << 8 | (uint32_t)(value) << 16)
#define FRAME_PDO_HI(sample, version) ((uint32_t)(sample) | (uint32_t)(version) << 16)
#define FRAME_EMCY_LO(code, reg, faults) ((uint32_t)(code) | (uint32_t)(reg) << 16 | (uint32_t)(faults) << 24)
#define FRAME_EMCY_HI(faults, sample, mode) ((uint32_t)(faults) >> 8 | (uint32_t)(sample) << 8 | (uint32_t)(mode) << 24)

/* The E2E CRC of an 8-byte PDO with identifier cob (its data id 0xD000 | cob): over data[1..7]. */
uint8_t frames_pdo_crc(uint32_t cob, const uint8_t *data);

/* A PDO (ADC or DAC) of identifier cob with the payload words lo (FRAME_PDO_LO) and hi (FRAME_PDO_HI), its CRC
 * written into byte 0 (e2e_protect): frames_encode_pdo without its checks and masks, for a sender whose frames
 * are valid by construction (the unit: app_start refuses a node outside 1..127 and then runs no set, every
 * checked set being of a node 1..127; its DAC status bits and counter are in range). The unit's other frames
 * are can_put8 of the FRAME_EMCY_* words and frames_put_heartbeat. */
void frames_put_pdo(can_frame_t *out, uint32_t cob, uint32_t lo, uint32_t hi);
void frames_put_heartbeat(const frame_t *f, can_frame_t *out);

int frames_decode_sync(const can_frame_t *in, frame_t *out);           /* of a received frame (its id, len, data) */
int frames_decode_pdo(const can_frame_t *in, int check_crc, frame_t *out);
int frames_decode_heartbeat(const can_frame_t *in, frame_t *out);
int frames_decode_emcy(const can_frame_t *in, frame_t *out);

/*
 * The receive path of a unit that has the kind already (frames_kind_of's: SYNC, ADC or DAC, the node checked
 * by the caller): what frames_decode_sync / _pdo do after it, in contract.frames.decode's order: the length,
 * then (ADC, DAC) the CRC when check_crc, the reserved fields. Writes sample, value, version, counter and
 * status (not kind, node) whatever it returns: only a FRAME_OK frame's own fields mean anything (a SYNC's:
 * sample), no frame_t need be zeroed first.
 */
int frames_decode_rx(const can_frame_t *in, int kind, int check_crc, frame_t *out);

#endif

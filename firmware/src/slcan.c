/*
 * slcan.c - the SLCAN line protocol of slcan.h.
 */
#include "slcan.h"

static const char hex[] = "0123456789ABCDEF";

void slcan_init(slcan_t *s)
{
    s->len = 0;
    s->overflow = 0;
    s->open = 0;
    s->bitrate = 0xFF;
}

static int hexval(char c)
{
    if (c >= '0' && c <= '9') {
        return c - '0';
    }
    if (c >= 'A' && c <= 'F') {
        return c - 'A' + 10;
    }
    if (c >= 'a' && c <= 'f') {
        return c - 'a' + 10;
    }
    return -1;
}

/* value of count hex digits at p, or -1 */
static int32_t hexn(const char *p, int count)
{
    int32_t v = 0;
    int i;

    for (i = 0; i < count; i++) {
        int d = hexval(p[i]);
        if (d < 0) {
            return -1;
        }
        v = v * 16 + d;
    }
    return v;
}

/* "tIIIL<data>" -> frame; 0 or -1 */
static int parse_frame(const slcan_t *s, can_frame_t *f)
{
    int32_t id, dlc;
    int i;

    if (s->len < 5) {
        return -1;
    }
    id = hexn(&s->line[1], 3);
    dlc = hexn(&s->line[4], 1);
    if (id < 0 || id > 0x7FF || dlc < 0 || dlc > 8 || s->len != 5 + 2 * dlc) {
        return -1;
    }
    f->id = (uint32_t)id;
    f->len = (uint8_t)dlc;
    for (i = 0; i < dlc; i++) {
        int32_t b = hexn(&s->line[5 + 2 * i], 2);
        if (b < 0) {
            return -1;
        }
        f->data[i] = (uint8_t)b;
    }
    return 0;
}

static void put_reply(char *reply, const char *text)
{
    int i = 0;

    while (text[i] && i < SLCAN_REPLY_MAX - 1) {
        reply[i] = text[i];
        i++;
    }
    reply[i] = '\0';
}

/* One complete line; returns what slcan_feed returns. */
static int line(slcan_t *s, can_frame_t *frame, char *reply)
{
    char cmd = s->line[0];
    int ok = 0, rc = SLCAN_NONE;

    if (cmd == 'S' && s->len == 2 && !s->open && s->line[1] >= '0' && s->line[1] <= '8') {
        s->bitrate = (uint8_t)(s->line[1] - '0');
        ok = 1;
    } else if (cmd == 's' && s->len == 5 && !s->open && hexn(&s->line[1], 4) >= 0) {
        ok = 1;
    } else if ((cmd == 'O' || cmd == 'L') && s->len == 1 && !s->open) {
        s->open = cmd == 'O' ? 1 : 2;
        ok = 1;
        rc = SLCAN_OPENED;
    } else if (cmd == 'C' && s->len == 1) {
        s->open = 0;
        ok = 1;
    } else if (cmd == 'V' && s->len == 1) {
        put_reply(reply, "V0101\r");
        return SLCAN_NONE;
    } else if (cmd == 'N' && s->len == 1) {
        put_reply(reply, "NFW01\r");
        return SLCAN_NONE;
    } else if (cmd == 'F' && s->len == 1) {
        put_reply(reply, "F00\r");
        return SLCAN_NONE;
    } else if (cmd == 'Z' && s->len == 2 && (s->line[1] == '0' || s->line[1] == '1')) {
        ok = 1;
    } else if (cmd == 't' && s->open == 1 && parse_frame(s, frame) == 0) {
        ok = 1;
        rc = SLCAN_FRAME;
    }
    put_reply(reply, ok ? "\r" : "\a");
    return ok ? rc : SLCAN_NONE;
}

int slcan_feed(slcan_t *s, uint8_t byte, can_frame_t *frame, char reply[SLCAN_REPLY_MAX])
{
    int rc = SLCAN_NONE;

    reply[0] = '\0';
    if (byte == '\n') {
        return SLCAN_NONE;
    }
    if (byte != '\r') {
        if (s->len < SLCAN_LINE_MAX) {
            s->line[s->len++] = (char)byte;
        } else {
            s->overflow = 1;
        }
        return SLCAN_NONE;
    }
    if (s->overflow) {
        put_reply(reply, "\a");
    } else if (s->len) {
        rc = line(s, frame, reply);
    }
    s->len = 0;
    s->overflow = 0;
    return rc;
}

size_t slcan_format(const can_frame_t *frame, char out[SLCAN_LINE_MAX])
{
    size_t n = 0;
    int i, len = frame->len > 8 ? 8 : frame->len;

    out[n++] = 't';
    out[n++] = hex[(frame->id >> 8) & 0x7u];
    out[n++] = hex[(frame->id >> 4) & 0xFu];
    out[n++] = hex[frame->id & 0xFu];
    out[n++] = hex[len];
    for (i = 0; i < len; i++) {
        out[n++] = hex[frame->data[i] >> 4];
        out[n++] = hex[frame->data[i] & 0xFu];
    }
    out[n++] = '\r';
    out[n] = '\0';
    return n;
}

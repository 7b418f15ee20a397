/* status_wire.h - the bus's public decoder: status_t from bytes that came off
 * the network, safely (src/bus/wire.h): what the client and any other reader
 * of PREFIX_STATUS decode with. */
#ifndef TOFMOSAIC_STATUS_WIRE_H
#define TOFMOSAIC_STATUS_WIRE_H

#include <stddef.h>

#include "tofmosaic_status_t.h"

#define STATUS_MAX_BYTES 65536   /* far more than the daemon sends (8 parts of 256 characters) */
#define STATUS_MAX_PARTS 64

/* Decodes buf into *out (zeroed first). 0, or -EPROTO with why set (the
 * struct then holds nothing to free). On 0 the caller frees it with
 * tofmosaic_status_t_decode_cleanup. */
int status_decode(const void *buf, size_t len, tofmosaic_status_t *out, char *why, size_t whylen);

#endif

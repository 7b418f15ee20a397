/* clock.h - the two clocks: wall time for stamps, monotonic for intervals. */
#ifndef TOFMOSAIC_CLOCK_H
#define TOFMOSAIC_CLOCK_H

#include <stdint.h>

int64_t clock_utime(void);      /* µs since the Unix epoch (CLOCK_REALTIME) */
int64_t clock_mono_us(void);    /* µs, CLOCK_MONOTONIC */

#endif

/* clock.h - the two clocks: wall time for stamps, monotonic for intervals.
 * Every module reads them here, not from clock_gettime of its own. */
#ifndef TOFMOSAIC_CLOCK_H
#define TOFMOSAIC_CLOCK_H

#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

int64_t clock_utime(void);      /* µs since the Unix epoch (CLOCK_REALTIME) */
int64_t clock_mono_us(void);    /* µs, CLOCK_MONOTONIC */
int64_t clock_mono_ns(void);    /* ns, CLOCK_MONOTONIC: the GPIO pulse deadlines */
double clock_mono_ms(void);     /* ms with a fraction, CLOCK_MONOTONIC: timings that are reported */

#ifdef __cplusplus
}
#endif

#endif

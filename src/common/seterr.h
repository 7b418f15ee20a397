/* seterr.h - the one way an error is worded into a caller's buffer, for
 * every room that fills an `err, errlen` pair. */
#ifndef TOFMOSAIC_COMMON_SETERR_H
#define TOFMOSAIC_COMMON_SETERR_H

#include <stddef.h>

#ifdef __cplusplus
extern "C" {
#endif

/* printf into err when there is one (err NULL or errlen 0: nothing). */
void tm_seterr(char *err, size_t errlen, const char *fmt, ...) __attribute__((format(printf, 3, 4)));

#ifdef __cplusplus
}
#endif

#endif

/* tmpdir.h - a fresh directory under /tmp for each test, removed after;
 * cmocka setup/teardown functions and a path formatter. */
#ifndef TOFMOSAIC_TEST_TMPDIR_H
#define TOFMOSAIC_TEST_TMPDIR_H

/* *state = the directory's path (malloc'd). 0 or -1. */
int tmpdir_setup(void **state);
/* Removes the directory *state names, whatever it holds. */
int tmpdir_teardown(void **state);
/* printf into one of 8 rotating static buffers: for paths built inline. */
char *tmpdir_pathf(const char *fmt, ...) __attribute__((format(printf, 1, 2)));

#endif

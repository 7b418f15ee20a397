/* tum.c - pose files in the TUM RGB-D format ("timestamp tx ty tz qx qy qz qw"),
 * the format evo and the TUM tools read. */
#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "store/store_private.h"
#include "tofmosaic/store/store.h"

#define TUM_MAX_LINE 4096
#define TUM_QUAT_TOLERANCE 1e-3

static const char *const field_names[8] = { "timestamp", "tx", "ty", "tz", "qx", "qy", "qz", "qw" };

/* -0.000000000 and 0.000000000 are one value: print rounding noise as 0 so
 * that files written from equal poses compare equal. */
static double tidy(double v, double unit)
{
	return fabs(v) < 0.5 * unit ? 0.0 : v;
}

int tum_write(const char *path, const struct tum_entry *e, int n, bool do_fsync)
{
	if (!path || n < 0 || (n > 0 && !e))
		return -EINVAL;
	for (int i = 0; i < n; i++) {
		if (!isfinite(e[i].timestamp))
			return -EINVAL;
		for (int k = 0; k < 3; k++)
			if (!isfinite(e[i].pose.t[k]))
				return -EINVAL;
		for (int k = 0; k < 4; k++)
			if (!isfinite(e[i].pose.q[k]))
				return -EINVAL;
	}
	char *buf = NULL;
	size_t len = 0;
	FILE *f = open_memstream(&buf, &len);
	if (!f)
		return -ENOMEM;
	fputs("# timestamp tx ty tz qx qy qz qw\n", f);
	for (int i = 0; i < n; i++) {
		const struct tm_pose *p = &e[i].pose;
		fprintf(f, "%.6f %.9f %.9f %.9f %.9f %.9f %.9f %.9f\n", tidy(e[i].timestamp, 1e-6),
			tidy(p->t[0], 1e-9), tidy(p->t[1], 1e-9), tidy(p->t[2], 1e-9), tidy(p->q[0], 1e-9),
			tidy(p->q[1], 1e-9), tidy(p->q[2], 1e-9), tidy(p->q[3], 1e-9));
	}
	bool bad = ferror(f) != 0;
	if (fclose(f) != 0 || bad) {
		free(buf);
		return -ENOMEM;
	}
	int r = store_write_atomic(path, buf, len, do_fsync);
	free(buf);
	return r;
}

/* Parses one non-comment line into e. NULL, or why not (in why). */
static const char *parse_line(char *line, struct tum_entry *e, char *why, size_t whylen)
{
	double v[8];
	int nf = 0;
	char *save = NULL;
	for (char *tok = strtok_r(line, " \t\r\v\f", &save); tok; tok = strtok_r(NULL, " \t\r\v\f", &save)) {
		if (nf == 8) {
			nf++;
			break;
		}
		char *end;
		errno = 0;
		double x = strtod(tok, &end);
		if (end == tok || *end != '\0') {
			snprintf(why, whylen, "%s: \"%.32s\" is not a number", field_names[nf], tok);
			return why;
		}
		if (!isfinite(x)) {
			snprintf(why, whylen, "%s: \"%.32s\" is not a finite number", field_names[nf], tok);
			return why;
		}
		v[nf++] = x;
	}
	if (nf != 8) {
		snprintf(why, whylen, "expected 8 fields (timestamp tx ty tz qx qy qz qw), got %s%d",
			 nf > 8 ? "more than " : "", nf > 8 ? 8 : nf);
		return why;
	}
	double qn = sqrt(v[4] * v[4] + v[5] * v[5] + v[6] * v[6] + v[7] * v[7]);
	if (!(fabs(qn - 1.0) <= TUM_QUAT_TOLERANCE)) {
		snprintf(why, whylen, "quaternion (qx qy qz qw) has norm %.6g, expected 1", qn);
		return why;
	}
	e->timestamp = v[0];
	for (int k = 0; k < 3; k++)
		e->pose.t[k] = v[1 + k];
	for (int k = 0; k < 4; k++)
		e->pose.q[k] = v[4 + k] / qn;
	return NULL;
}

int tum_read(const char *path, struct tum_entry **out, int *n, char *err, size_t errlen)
{
	*out = NULL;
	*n = 0;
	char *text = NULL;
	size_t len = 0;
	int r = store_read_file(path, STORE_MAX_FILE, &text, &len);
	if (r < 0) {
		if (r == -EFBIG)
			tm_seterr(err, errlen, "%s: larger than %u MB, refused", path, STORE_MAX_FILE >> 20);
		else
			tm_seterr(err, errlen, "%s: %s", path, strerror(-r));
		return r;
	}

	struct tum_entry *v = NULL;
	int count = 0, cap = 0;
	char line[TUM_MAX_LINE + 1], why[160];
	size_t lineno = 0;
	r = 0;
	for (size_t pos = 0; pos < len;) {
		lineno++;
		const char *start = text + pos;
		const char *nl = memchr(start, '\n', len - pos);
		size_t n_line = nl ? (size_t)(nl - start) : len - pos;
		pos += n_line + (nl ? 1 : 0);
		if (n_line > TUM_MAX_LINE) {
			tm_seterr(err, errlen, "%s:%zu: line longer than %d bytes", path, lineno, TUM_MAX_LINE);
			r = -EINVAL;
			break;
		}
		if (memchr(start, '\0', n_line)) {
			tm_seterr(err, errlen, "%s:%zu: NUL byte in the line", path, lineno);
			r = -EINVAL;
			break;
		}
		memcpy(line, start, n_line);
		line[n_line] = '\0';
		const char *p = line + strspn(line, " \t\r\v\f");
		if (*p == '\0' || *p == '#')
			continue;
		if (count == cap) {
			if (cap >= (1 << 24)) {
				tm_seterr(err, errlen, "%s:%zu: too many poses", path, lineno);
				r = -EFBIG;
				break;
			}
			int ncap = cap ? cap * 2 : 64;
			struct tum_entry *nv = realloc(v, (size_t)ncap * sizeof(*nv));
			if (!nv) {
				tm_seterr(err, errlen, "%s: out of memory", path);
				r = -ENOMEM;
				break;
			}
			v = nv;
			cap = ncap;
		}
		if (parse_line(line, &v[count], why, sizeof(why))) {
			tm_seterr(err, errlen, "%s:%zu: %s", path, lineno, why);
			r = -EINVAL;
			break;
		}
		count++;
	}
	free(text);
	if (r < 0) {
		free(v);
		return r;
	}
	if (count == 0) {
		free(v);
		v = NULL;
	}
	*out = v;
	*n = count;
	return 0;
}

int tum_match(const struct tum_entry *e, int n, const int64_t *utimes, int nf, int *match)
{
	int unmatched = 0;
	for (int i = 0; i < nf; i++)
		match[i] = -1;
	for (int k = 0; k < n; k++) {
		int best = -1;
		double bd = TUM_MATCH_S;
		for (int i = 0; i < nf; i++) {
			double d = fabs(e[k].timestamp - (double)utimes[i] * 1e-6);
			if (d <= bd) {
				bd = d;
				best = i;
			}
		}
		if (best < 0)
			unmatched++;
		else
			match[best] = k;
	}
	return unmatched;
}

/* import_sr4000.c - the two SR4000 recording formats (include/tofmosaic/
 * import.h), parsed from memory without trusting a byte of them.
 *
 * Every read is bounded by the buffer's end: bdat by its one valid size,
 * mesa-dat by a cursor that walks lines with memchr and copies each number
 * into a small local buffer before strtod sees it (the input is not
 * NUL-terminated). Counts never come from the data: the image size is the
 * SR4000's, and every section must fill it exactly. */
#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "store/store_private.h"
#include "tofmosaic/store/import.h"
#include "tofmosaic/store/store.h"

int imp_format_from_name(const char *name)
{
	if (name && strcmp(name, "bdat") == 0)
		return IMP_BDAT;
	if (name && strcmp(name, "mesa-dat") == 0)
		return IMP_MESA_DAT;
	return -EINVAL;
}

const char *imp_format_name(enum imp_format f)
{
	switch (f) {
	case IMP_BDAT: return "bdat";
	case IMP_MESA_DAT: return "mesa-dat";
	}
	return "unknown";
}

void imp_record_free(struct imp_record *r)
{
	if (!r)
		return;
	free(r->x);
	free(r->y);
	free(r->z);
	free(r->depth);
	free(r->amplitude);
	free(r->confidence);
	memset(r, 0, sizeof(*r));
}

static int record_alloc(struct imp_record *r)
{
	memset(r, 0, sizeof(*r));
	r->width = IMP_WIDTH;
	r->height = IMP_HEIGHT;
	r->x = calloc(IMP_PIXELS, sizeof(float));
	r->y = calloc(IMP_PIXELS, sizeof(float));
	r->z = calloc(IMP_PIXELS, sizeof(float));
	r->depth = calloc(IMP_PIXELS, sizeof(uint16_t));
	r->amplitude = calloc(IMP_PIXELS, sizeof(uint16_t));
	r->confidence = calloc(IMP_PIXELS, sizeof(uint16_t));
	if (!r->x || !r->y || !r->z || !r->depth || !r->amplitude || !r->confidence) {
		imp_record_free(r);
		return -ENOMEM;
	}
	return 0;
}

/* z [m] as read (the text's own digits, not a float of them) -> mm, or 0. */
static uint16_t depth_mm(double z)
{
	double mm = round(z * 1000.0);
	if (!isfinite(z) || z < TM_MIN_DEPTH_M || mm > 65535.0)
		return 0;
	return (uint16_t)mm;
}

/* The counts, once the images are in. */
static void record_finish(struct imp_record *r)
{
	r->invalid = r->saturated = 0;
	for (size_t i = 0; i < IMP_PIXELS; i++) {
		r->invalid += r->depth[i] == 0;
		r->saturated += (r->amplitude[i] & TM_AMP_SATURATED) != 0;
	}
}

/* A value that an SR4000 cannot have produced: the file is damaged. */
static bool coord_ok(double v)
{
	return !isfinite(v) || fabs(v) <= IMP_MAX_COORD_M;
}

/* --- bdat ---------------------------------------------------------------- */

static float le_float(const unsigned char *p)
{
	uint32_t u = (uint32_t)p[0] | (uint32_t)p[1] << 8 | (uint32_t)p[2] << 16 | (uint32_t)p[3] << 24;
	float f;
	memcpy(&f, &u, sizeof(f));
	return f;
}

static uint16_t le16(const unsigned char *p)
{
	return (uint16_t)(p[0] | p[1] << 8);
}

int imp_parse_bdat(const void *buf, size_t len, const char *name, struct imp_record *out, char *err,
		   size_t errlen)
{
	static const char *const block[3] = { "z", "x", "y" };
	if (!name)
		name = "bdat";
	memset(out, 0, sizeof(*out));
	if (!buf || len != IMP_BDAT_SIZE) {
		tm_seterr(err, errlen,
			     "%s: %zu bytes, expected %zu (176x144 pixels: z, x, y float32, then amplitude, "
			     "confidence uint16)",
			     name, buf ? len : 0, IMP_BDAT_SIZE);
		return -EINVAL;
	}
	if (record_alloc(out) < 0) {
		tm_seterr(err, errlen, "%s: out of memory", name);
		return -ENOMEM;
	}
	const unsigned char *p = buf;
	float *dst[3] = { out->z, out->x, out->y };
	for (int b = 0; b < 3; b++) {
		for (size_t i = 0; i < IMP_PIXELS; i++) {
			float v = le_float(p + 4 * ((size_t)b * IMP_PIXELS + i));
			if (!coord_ok(v)) {
				tm_seterr(err, errlen,
					     "%s: pixel (%zu, %zu): %s = %g m is no SR4000 reading: the file is damaged "
					     "or not bdat",
					     name, i % IMP_WIDTH, i / IMP_WIDTH, block[b], (double)v);
				imp_record_free(out);
				return -EINVAL;
			}
			/* the camera's x and y grow towards column 0 and row 0; OpenCV's away */
			dst[b][i] = b == 0 ? v : -v;
			if (b == 0)
				out->depth[i] = depth_mm(v);
		}
	}
	const unsigned char *amp = p + 12 * (size_t)IMP_PIXELS, *conf = p + 14 * (size_t)IMP_PIXELS;
	for (size_t i = 0; i < IMP_PIXELS; i++) {
		out->amplitude[i] = le16(amp + 2 * i);
		out->confidence[i] = le16(conf + 2 * i);
	}
	record_finish(out);
	return 0;
}

/* --- mesa-dat ------------------------------------------------------------ */

enum section { SEC_Z, SEC_X, SEC_Y, SEC_AMP, SEC_CONF, SEC_TIME, SEC_N };

static const char *const section_names[SEC_N] = {
	[SEC_Z] = "Calibrated Distance",
	[SEC_X] = "Calibrated xVector",
	[SEC_Y] = "Calibrated yVector",
	[SEC_AMP] = "Amplitude",
	[SEC_CONF] = "Confidence map",
	[SEC_TIME] = "additional data / time stamp [ms]",
};

struct text {
	const char *p, *end;
	int line;
	const char *name;
	char *err;
	size_t errlen;
};

/* The next line as [*ls, *le), without its "\n" or "\r\n". */
static bool next_line(struct text *t, const char **ls, const char **le)
{
	if (t->p >= t->end)
		return false;
	const char *nl = memchr(t->p, '\n', (size_t)(t->end - t->p));
	*ls = t->p;
	*le = nl ? nl : t->end;
	t->p = nl ? nl + 1 : t->end;
	if (*le > *ls && (*le)[-1] == '\r')
		(*le)--;
	t->line++;
	return true;
}

static bool is_blank(char c)
{
	return c == ' ' || c == '\t';
}

/* Text from the file, made printable and short for a message. */
static void quote(const char *s, size_t n, char *out, size_t outlen)
{
	size_t j = 0;
	for (size_t i = 0; i < n && j + 4 < outlen; i++) {
		unsigned char c = (unsigned char)s[i];
		out[j++] = c < 0x20 || c >= 0x7f ? '?' : (char)c;
		if (j == 40 && i + 1 < n) {
			memcpy(out + j, "...", 3);
			j += 3;
			break;
		}
	}
	out[j] = '\0';
}

/* A section header ("% NAME"): its section, or -1 with err set. */
static int header(struct text *t, const char *ls, const char *le)
{
	const char *s = ls + 1;
	while (s < le && is_blank(*s))
		s++;
	while (le > s && is_blank(le[-1]))
		le--;
	size_t n = (size_t)(le - s);
	for (int k = 0; k < SEC_N; k++)
		if (strlen(section_names[k]) == n && memcmp(section_names[k], s, n) == 0)
			return k;
	char q[64];
	quote(s, n, q, sizeof(q));
	tm_seterr(t->err, t->errlen, "%s:%d: unknown section \"%% %s\"", t->name, t->line, q);
	return -1;
}

static uint16_t amplitude_u16(double v)
{
	if (!(v > 0))
		return 0; /* NaN, zero, negative */
	v = round(v);
	/* beyond 16 bits: the largest amplitude, not a claim of saturation */
	return v > 65535.0 ? 0x7fff : (uint16_t)v;
}

static uint16_t confidence_u16(double v)
{
	if (!(v > 0))
		return 0;
	v = round(v);
	return v > 65535.0 ? 0xffff : (uint16_t)v;
}

/* The SwissRanger software's text export writes the confidence map on its
 * own 3-bit scale (0..7); a scan directory holds it as the camera reports
 * it over USB, 0..0xFFFF with 0xFFFF best. A map with nothing above 7 is
 * taken for that scale and stretched, so the same thresholds mean the same
 * thing for imported and live frames. Level c stands for a bin of eighths
 * and is taken at its lower edge, c/8: at c/7 the top level became 0xFFFF,
 * which the depth noise model reads as a perfect pixel (its floor, 1.5 mm
 * at 1.3 m), where the ualr recordings' top-level pixels scatter by about
 * 15 mm; at c/8 levels 7, 6, 5 give 19, 29 and 39 mm, near the 15-35 mm
 * measured over their four frames at one position. */
static void rescale_text_confidence(struct imp_record *r)
{
	for (size_t i = 0; i < IMP_PIXELS; i++)
		if (r->confidence[i] > 7)
			return;
	for (size_t i = 0; i < IMP_PIXELS; i++)
		r->confidence[i] = (uint16_t)(r->confidence[i] * 65536u / 8u);
}

/* Reads the numbers of one line into row (of IMP_WIDTH values; want = how
 * many must be there, 0 for "at least one"). Returns how many, or -1 with
 * err set. */
static int numbers(struct text *t, const char *ls, const char *le, double *row, int want)
{
	int n = 0;
	const char *s = ls;
	for (;;) {
		while (s < le && is_blank(*s))
			s++;
		if (s >= le)
			break;
		const char *e = s;
		while (e < le && !is_blank(*e))
			e++;
		char tok[64], *end = NULL;
		size_t len = (size_t)(e - s);
		double v = 0;
		if (len < sizeof(tok)) {
			memcpy(tok, s, len);
			tok[len] = '\0';
			v = strtod(tok, &end);
		}
		if (!end || end != tok + len) {
			char q[64];
			quote(s, len, q, sizeof(q));
			tm_seterr(t->err, t->errlen, "%s:%d: column %d: \"%s\" is not a number", t->name,
				     t->line, n + 1, q);
			return -1;
		}
		if (want && n >= want) {
			tm_seterr(t->err, t->errlen, "%s:%d: more than %d numbers", t->name, t->line, want);
			return -1;
		}
		if (n < IMP_WIDTH)
			row[n] = v;
		n++;
		s = e;
	}
	if (want && n != want) {
		tm_seterr(t->err, t->errlen, "%s:%d: %d numbers, expected %d", t->name, t->line, n, want);
		return -1;
	}
	return n;
}

/* Puts one row of a section into the record. */
static int store_row(struct text *t, struct imp_record *r, int sec, int rowi, const double *row)
{
	size_t base = (size_t)rowi * IMP_WIDTH;
	for (int u = 0; u < IMP_WIDTH; u++) {
		double v = row[u];
		size_t i = base + (size_t)u;
		if ((sec == SEC_Z || sec == SEC_X || sec == SEC_Y) && !coord_ok(v)) {
			tm_seterr(t->err, t->errlen,
				     "%s:%d: column %d: %g m is no SR4000 reading (beyond %g m)", t->name, t->line,
				     u + 1, v, IMP_MAX_COORD_M);
			return -1;
		}
		switch (sec) {
		case SEC_Z:
			r->z[i] = (float)v;
			r->depth[i] = depth_mm(v);
			break;
		/* the camera's x and y grow towards column 0 and row 0; OpenCV's away */
		case SEC_X: r->x[i] = (float)-v; break;
		case SEC_Y: r->y[i] = (float)-v; break;
		case SEC_AMP: r->amplitude[i] = amplitude_u16(v); break;
		case SEC_CONF: r->confidence[i] = confidence_u16(v); break;
		}
	}
	return 0;
}

/* A section that ends (at a header or the end): full, or an error. */
static int close_section(struct text *t, int sec, int rows)
{
	if (sec < 0 || sec == SEC_TIME || rows == IMP_HEIGHT)
		return 0;
	tm_seterr(t->err, t->errlen, "%s:%d: \"%% %s\" has %d rows, expected %d", t->name, t->line,
		     section_names[sec], rows, IMP_HEIGHT);
	return -1;
}

int imp_parse_mesa_dat(const void *buf, size_t len, const char *name, struct imp_record *out, char *err,
		       size_t errlen)
{
	struct text t = { buf, (const char *)buf + len, 0, name ? name : "mesa-dat", err, errlen };
	memset(out, 0, sizeof(*out));
	if (!buf) {
		tm_seterr(err, errlen, "%s: no data", t.name);
		return -EINVAL;
	}
	if (record_alloc(out) < 0) {
		tm_seterr(err, errlen, "%s: out of memory", t.name);
		return -ENOMEM;
	}
	double *row = malloc(IMP_WIDTH * sizeof(*row));
	if (!row) {
		imp_record_free(out);
		tm_seterr(err, errlen, "%s: out of memory", t.name);
		return -ENOMEM;
	}
	bool seen[SEC_N] = { false };
	int sec = -1, rows = 0;
	const char *ls, *le;
	while (next_line(&t, &ls, &le)) {
		const char *s = ls;
		while (s < le && is_blank(*s))
			s++;
		if (s == le)
			continue;
		if (*s == '%') {
			if (close_section(&t, sec, rows) < 0)
				goto fail;
			if ((sec = header(&t, s, le)) < 0)
				goto fail;
			if (seen[sec]) {
				tm_seterr(err, errlen, "%s:%d: a second \"%% %s\" section", t.name, t.line,
					     section_names[sec]);
				goto fail;
			}
			seen[sec] = true;
			rows = 0;
			continue;
		}
		if (sec < 0) {
			tm_seterr(err, errlen, "%s:%d: numbers before the first section header (\"%% %s\")",
				     t.name, t.line, section_names[SEC_Z]);
			goto fail;
		}
		if (sec == SEC_TIME) {
			if (rows > 0) {
				tm_seterr(err, errlen, "%s:%d: \"%% %s\" has more than one line", t.name, t.line,
					     section_names[sec]);
				goto fail;
			}
			if (numbers(&t, s, le, row, 0) < 0)
				goto fail;
			out->has_time = isfinite(row[0]) && row[0] >= 0;
			out->time_ms = out->has_time ? row[0] : 0.0;
			rows++;
			continue;
		}
		if (rows >= IMP_HEIGHT) {
			tm_seterr(err, errlen, "%s:%d: \"%% %s\" has more than %d rows", t.name, t.line,
				     section_names[sec], IMP_HEIGHT);
			goto fail;
		}
		if (numbers(&t, s, le, row, IMP_WIDTH) < 0 || store_row(&t, out, sec, rows, row) < 0)
			goto fail;
		rows++;
	}
	if (close_section(&t, sec, rows) < 0)
		goto fail;
	for (int k = 0; k < SEC_TIME; k++) {
		if (!seen[k]) {
			tm_seterr(err, errlen, "%s: no \"%% %s\" section%s", t.name, section_names[k],
				     t.line == 0 ? " (the file is empty)" : "");
			goto fail;
		}
	}
	free(row);
	rescale_text_confidence(out);
	record_finish(out);
	return 0;
fail:
	free(row);
	imp_record_free(out);
	return -EINVAL;
}

int imp_parse(enum imp_format f, const void *buf, size_t len, const char *name, struct imp_record *out,
	      char *err, size_t errlen)
{
	switch (f) {
	case IMP_BDAT: return imp_parse_bdat(buf, len, name, out, err, errlen);
	case IMP_MESA_DAT: return imp_parse_mesa_dat(buf, len, name, out, err, errlen);
	}
	memset(out, 0, sizeof(*out));
	tm_seterr(err, errlen, "%s: unknown format", name ? name : "import");
	return -EINVAL;
}

int imp_read_file(enum imp_format f, const char *path, struct imp_record *out, char *err, size_t errlen)
{
	memset(out, 0, sizeof(*out));
	size_t max = f == IMP_BDAT ? IMP_BDAT_SIZE : IMP_MAX_TEXT_SIZE;
	char *buf = NULL;
	size_t len = 0;
	int r = store_read_file(path, max, &buf, &len);
	if (r == -EFBIG) {
		if (f == IMP_BDAT)
			tm_seterr(err, errlen, "%s: larger than %zu bytes, the size of a bdat frame", path,
				     IMP_BDAT_SIZE);
		else
			tm_seterr(err, errlen, "%s: larger than %u MB, not one mesa-dat frame", path,
				     IMP_MAX_TEXT_SIZE >> 20);
		return r;
	}
	if (r < 0) {
		tm_seterr(err, errlen, "%s: %s", path, strerror(-r));
		return r;
	}
	r = imp_parse(f, buf, len, path, out, err, errlen);
	free(buf);
	return r;
}

/* config.c - the configuration's parser, printers and reload.
 *
 * A key is named once, in the rows of the room it belongs to (the list is
 * src/config/keys.c); the parser, cfg_set, the printers, the reload and the
 * documentation in conf/tofmosaic.conf all walk those rows. inih splits "key = value" lines and strips comments; our reader in
 * front of it feeds it one line per call, so every handler call knows its
 * line number (Debian builds inih with INI_HANDLER_LINENO off), and does
 * what inih cannot report line by line:
 *
 *  - lines longer than inih's buffer are reported and handed on blank
 *    (inih would silently split them);
 *  - leading whitespace is stripped, so an indented line is an ordinary line
 *    and never a Python-style continuation of the previous value;
 *  - section headers are checked and tracked here (inih would accept
 *    "[scan] junk" and truncate long names) and handed on blank;
 *  - a "key = value" line for which inih never called the handler is a
 *    syntax error; inih itself only reports the first one.
 *
 * Values are parsed into a copy of the config, so a file with any error
 * changes nothing. Every string value is one that a config line can carry
 * (no control characters, no surrounding blanks, no " ;", not too long for
 * a line), which is what makes cfg_print's output load back identically. */
#include <ctype.h>
#include <errno.h>
#include <limits.h>
#include <math.h>
#include <pthread.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include <ini.h>

#include "tofmosaic/config/config.h"

/* The longest line inih takes whole: its buffer also holds "\r\n\0". */
#define LINE_MAX_CHARS (INI_MAX_LINE - 3)

/* --- the table ---------------------------------------------------------- */

/* The rows of every room, in the order of src/config/keys.c, gathered once:
 * a NULL-terminated list the functions below walk. */
#define CFG_MAX_KEYS 512

static const struct cfg_key *all[CFG_MAX_KEYS + 1];
static size_t nall;
static pthread_once_t gathered = PTHREAD_ONCE_INIT;

static void gather(void)
{
	const struct cfg_key *const *tables = cfg_tables();
	for (size_t t = 0; tables[t]; t++)
		for (const struct cfg_key *k = tables[t]; k->name; k++) {
			if (nall == CFG_MAX_KEYS)
				abort();	/* raise CFG_MAX_KEYS; tests/unit/test_config meets it first */
			all[nall++] = k;
		}
}

static const struct cfg_key *const *keys(void)
{
	pthread_once(&gathered, gather);
	return all;
}

/* for (EACH_KEY(k)) { ... k ... }: every row; k_at is its place in the list. */
#define EACH_KEY(k) const struct cfg_key *const *k##_at = keys(), *k; (k = *k##_at); k##_at++

size_t cfg_key_count(void)
{
	keys();
	return nall;
}

const struct cfg_key *cfg_key_at(size_t i)
{
	return i < cfg_key_count() ? all[i] : NULL;
}

/* --- small helpers ------------------------------------------------------ */

static void *field(struct tm_config *cfg, const struct cfg_key *k)
{
	return (char *)cfg + k->offset;
}

static const void *cfield(const struct tm_config *cfg, const struct cfg_key *k)
{
	return (const char *)cfg + k->offset;
}

/* The shortest %g text that reads back to v, without an exponent where
 * plain digits are as exact (so 12000, not 1.2e+04). */
static void fmt_double(char *buf, size_t n, double v)
{
	int prec = 1;
	for (; prec < 17; prec++) {
		snprintf(buf, n, "%.*g", prec, v);
		if (strtod(buf, NULL) == v)
			break;
	}
	snprintf(buf, n, "%.*g", prec, v);
	const char *e = strchr(buf, 'e');
	if (e) {
		int x = atoi(e + 1);
		if (x >= 0 && x < 17)
			snprintf(buf, n, "%.*g", x + 1, v);
	}
}

/* s made safe and short for a message: printable ASCII, at most 48 chars. */
static const char *shown(const char *s, char *buf, size_t n)
{
	size_t i = 0, j = 0;
	for (; s[i] && j + 4 < n; i++, j++) {
		if (i == 48) {
			memcpy(buf + j, "...", 3);
			j += 3;
			break;
		}
		unsigned char c = (unsigned char)s[i];
		buf[j] = c >= 0x20 && c < 0x7f ? (char)c : '?';
	}
	buf[j] = '\0';
	return buf;
}

/* The longest string k takes: its field, and one config line "name = value". */
static size_t string_max(const struct cfg_key *k)
{
	size_t max = k->size - 1, room = LINE_MAX_CHARS - strlen(k->name) - 3;
	return room < max ? room : max;
}

/* Whether the row at *at is the first of its section. */
static bool starts_section(const struct cfg_key *const *at)
{
	return at == keys() || strcmp(at[-1]->section, (*at)->section) != 0;
}

/* The label of an enum row's value v, or NULL. */
static const char *label_of(const struct cfg_key *k, int v)
{
	return k->label ? k->label(v) : NULL;
}

static void fmt_range(const struct cfg_key *k, char *buf, size_t n)
{
	char lo[32], hi[32];
	fmt_double(lo, sizeof(lo), k->min);
	fmt_double(hi, sizeof(hi), k->max);
	snprintf(buf, n, "%s..%s", lo, hi);
}

static void fmt_choices(const struct cfg_key *k, char *buf, size_t n, const char *sep)
{
	size_t len = 0;
	buf[0] = '\0';
	const char *c;
	for (int i = 0; (c = label_of(k, i)); i++) {
		int w = snprintf(buf + len, n - len, "%s%s", i ? sep : "", c);
		if (w < 0 || (size_t)w >= n - len)
			break;
		len += (size_t)w;
	}
}

/* Case-insensitive edit distance, or SIZE_MAX for long strings. */
static size_t distance(const char *a, const char *b)
{
	size_t la = strlen(a), lb = strlen(b), row[65];
	if (la > 64 || lb > 64)
		return SIZE_MAX;
	for (size_t j = 0; j <= lb; j++)
		row[j] = j;
	for (size_t i = 1; i <= la; i++) {
		size_t diag = row[0];
		row[0] = i;
		for (size_t j = 1; j <= lb; j++) {
			size_t up = row[j];
			size_t cost = tolower((unsigned char)a[i - 1]) != tolower((unsigned char)b[j - 1]);
			size_t best = diag + cost;
			if (up + 1 < best)
				best = up + 1;
			if (row[j - 1] + 1 < best)
				best = row[j - 1] + 1;
			row[j] = best;
			diag = up;
		}
	}
	return row[lb];
}

/* The edit distance when near enough to suggest (about half of the shorter
 * name may differ), else SIZE_MAX. */
static size_t near_distance(const char *typed, const char *known)
{
	size_t lt = strlen(typed), lk = strlen(known);
	size_t m = lt < lk ? lt : lk, limit = m / 2 > 1 ? m / 2 : 1;
	if ((lt > lk ? lt - lk : lk - lt) > limit)
		return SIZE_MAX;	/* the distance is at least the length difference */
	size_t d = distance(typed, known);
	return d <= limit ? d : SIZE_MAX;
}

/* The section's canonical name (a pointer into the table), or NULL. */
static const char *find_section(const char *name)
{
	for (EACH_KEY(k))
		if (strcmp(k->section, name) == 0)
			return k->section;
	return NULL;
}

const struct cfg_key *cfg_find(const char *section, const char *name)
{
	if (!section || !name)
		return NULL;
	for (EACH_KEY(k))
		if (strcmp(k->section, section) == 0 && strcmp(k->name, name) == 0)
			return k;
	return NULL;
}

const char *cfg_label(const struct tm_config *cfg, const char *section, const char *name)
{
	const struct cfg_key *k = cfg_find(section, name);
	if (!k || k->type != CFG_ENUM)
		return NULL;
	int v;
	memcpy(&v, cfield(cfg, k), sizeof(v));
	return label_of(k, v);
}

static void suggest_section(const char *typed, char *buf, size_t n)
{
	const char *best = NULL;
	size_t bestd = SIZE_MAX;
	buf[0] = '\0';
	for (EACH_KEY(k)) {
		if (!starts_section(k_at))
			continue;
		size_t d = near_distance(typed, k->section);
		if (d < bestd) {
			best = k->section;
			bestd = d;
		}
	}
	if (best)
		snprintf(buf, n, ", did you mean [%s]?", best);
}

/* After "unknown key": the nearest key of the section, else the section that
 * has this key, else the nearest key anywhere. */
static void suggest_key(const char *section, const char *typed, char *buf, size_t n)
{
	const struct cfg_key *best = NULL;
	size_t bestd = SIZE_MAX;
	buf[0] = '\0';
	for (EACH_KEY(k)) {
		if (strcmp(k->section, section) != 0)
			continue;
		size_t d = near_distance(typed, k->name);
		if (d < bestd) {
			best = k;
			bestd = d;
		}
	}
	if (best) {
		snprintf(buf, n, ", did you mean '%s'?", best->name);
		return;
	}
	for (EACH_KEY(k)) {
		size_t d = near_distance(typed, k->name);
		if (d < bestd) {
			best = k;
			bestd = d;
		}
	}
	if (best)
		snprintf(buf, n, ", did you mean '%s' in [%s]?", best->name, best->section);
}

/* --- values ------------------------------------------------------------- */

static int parse_bool(const char *v, bool *out)
{
	static const char *const yes[] = { "true", "yes", "on", "1" };
	static const char *const no[] = { "false", "no", "off", "0" };
	for (size_t i = 0; i < sizeof(yes) / sizeof(yes[0]); i++) {
		if (strcasecmp(v, yes[i]) == 0) {
			*out = true;
			return 0;
		}
		if (strcasecmp(v, no[i]) == 0) {
			*out = false;
			return 0;
		}
	}
	return -EINVAL;
}

/* Decimal integers only: an optional sign, digits, nothing after them.
 * 0, -EINVAL or -ERANGE. */
static int parse_integer(const char *v, bool is_unsigned, long long *out)
{
	const char *p = v;
	if (*p == '+' || *p == '-')
		p++;
	if (!isdigit((unsigned char)*p))
		return -EINVAL;
	for (const char *q = p; *q; q++)
		if (!isdigit((unsigned char)*q))
			return -EINVAL;
	if (is_unsigned && *v == '-')
		return -ERANGE;
	errno = 0;
	long long x = strtoll(v, NULL, 10);
	if (errno == ERANGE)
		return -ERANGE;
	*out = x;
	return 0;
}

/* Decimal numbers only: no hex, no nan or inf. 0, -EINVAL or -ERANGE. */
static int parse_double(const char *v, double *out)
{
	bool digit = false;
	for (const char *p = v; *p; p++) {
		if (isdigit((unsigned char)*p))
			digit = true;
		else if (!strchr("+-.eE", *p))
			return -EINVAL;
	}
	if (!digit)
		return -EINVAL;
	char *end;
	errno = 0;
	double x = strtod(v, &end);
	if (end == v || *end)
		return -EINVAL;
	if (!isfinite(x))
		return -ERANGE;
	*out = x;	/* an underflow to a denormal or 0 is kept: it is in no range's way */
	return 0;
}

/* Why a string cannot be written as a config value, or NULL. */
static const char *unwritable(const char *v)
{
	size_t len = strlen(v);
	if (len && (isspace((unsigned char)v[0]) || isspace((unsigned char)v[len - 1])))
		return "leading or trailing blanks would be lost";
	for (const char *p = v; *p; p++) {
		unsigned char c = (unsigned char)*p;
		if (c < 0x20 || c == 0x7f)
			return "control characters are not allowed";
		if (*p == ';' && p > v && isspace((unsigned char)p[-1]))
			return "a ';' after a blank would start a comment";
	}
	return NULL;
}

/* Parses v for k into cfg; writes nothing on error and says why. */
static int parse_value(const struct cfg_key *k, const char *v, struct tm_config *cfg,
		       char *why, size_t n)
{
	char sv[64], range[80];
	void *dst = field(cfg, k);
	switch (k->type) {
	case CFG_BOOL: {
		bool b;
		if (parse_bool(v, &b) < 0) {
			snprintf(why, n, "bad value '%s': expected true or false (or yes/no, on/off, 1/0)",
				 shown(v, sv, sizeof(sv)));
			return -EINVAL;
		}
		memcpy(dst, &b, sizeof(b));
		return 0;
	}
	case CFG_INT:
	case CFG_UINT: {
		long long x = 0;
		int r = parse_integer(v, k->type == CFG_UINT, &x);
		bool bad = r < 0 || (double)x < k->min || (double)x > k->max;
		if (bad)	/* only then: shortest-form doubles cost ~30 snprintf calls */
			fmt_range(k, range, sizeof(range));
		if (r == -EINVAL) {
			snprintf(why, n, "bad value '%s': expected a decimal integer in %s",
				 shown(v, sv, sizeof(sv)), range);
			return -EINVAL;
		}
		if (bad) {
			snprintf(why, n, "out of range: %s (%s)", shown(v, sv, sizeof(sv)), range);
			return -EINVAL;
		}
		if (k->type == CFG_INT) {
			int i = (int)x;
			memcpy(dst, &i, sizeof(i));
		} else {
			unsigned u = (unsigned)x;
			memcpy(dst, &u, sizeof(u));
		}
		return 0;
	}
	case CFG_DOUBLE: {
		double x = 0;
		int r = parse_double(v, &x);
		bool bad = r < 0 || x < k->min || x > k->max;
		if (bad)
			fmt_range(k, range, sizeof(range));
		if (r == -EINVAL) {
			snprintf(why, n, "bad value '%s': expected a decimal number in %s",
				 shown(v, sv, sizeof(sv)), range);
			return -EINVAL;
		}
		if (bad) {
			snprintf(why, n, "out of range: %s (%s)", shown(v, sv, sizeof(sv)), range);
			return -EINVAL;
		}
		memcpy(dst, &x, sizeof(x));
		return 0;
	}
	case CFG_STRING: {
		size_t len = strlen(v), max = string_max(k);
		if (len > max) {
			snprintf(why, n, "value too long (%zu characters; at most %zu)", len, max);
			return -EINVAL;
		}
		const char *bad = unwritable(v);
		if (!bad && k->check)
			bad = k->check(v);
		if (bad) {
			snprintf(why, n, "bad value '%s': %s", shown(v, sv, sizeof(sv)), bad);
			return -EINVAL;
		}
		memset(dst, 0, k->size);
		memcpy(dst, v, len);
		return 0;
	}
	case CFG_ENUM:
	{
		const char *c;
		for (int i = 0; (c = label_of(k, i)); i++)
			if (strcasecmp(v, c) == 0) {
				memcpy(dst, &i, sizeof(i));
				return 0;
			}
	}
		fmt_choices(k, range, sizeof(range), "|");
		snprintf(why, n, "bad value '%s': expected one of %s", shown(v, sv, sizeof(sv)), range);
		return -EINVAL;
	}
	snprintf(why, n, "key of unknown type");
	return -EINVAL;
}

static void format_value(const struct tm_config *cfg, const struct cfg_key *k, char *buf, size_t n)
{
	const void *src = cfield(cfg, k);
	switch (k->type) {
	case CFG_BOOL: {
		bool b;
		memcpy(&b, src, sizeof(b));
		snprintf(buf, n, "%s", b ? "true" : "false");
		return;
	}
	case CFG_INT: {
		int i;
		memcpy(&i, src, sizeof(i));
		snprintf(buf, n, "%d", i);
		return;
	}
	case CFG_UINT: {
		unsigned u;
		memcpy(&u, src, sizeof(u));
		snprintf(buf, n, "%u", u);
		return;
	}
	case CFG_DOUBLE: {
		double d;
		memcpy(&d, src, sizeof(d));
		fmt_double(buf, n, d);
		return;
	}
	case CFG_STRING:
		snprintf(buf, n, "%.*s", (int)strnlen(src, k->size), (const char *)src);
		return;
	case CFG_ENUM: {
		int i;
		memcpy(&i, src, sizeof(i));
		const char *c = label_of(k, i);
		snprintf(buf, n, "%s", c ? c : "?");
		return;
	}
	}
	buf[0] = '\0';
}

/* --- defaults, set, print, reload --------------------------------------- */

void cfg_defaults(struct tm_config *cfg)
{
	char why[256];
	memset(cfg, 0, sizeof(*cfg));
	for (EACH_KEY(k))
		if (parse_value(k, k->def, cfg, why, sizeof(why)) < 0)
			abort();	/* a broken table; tests/unit/test_config catches it first */
}

int cfg_set(struct tm_config *cfg, const char *section, const char *name, const char *value,
	    char *err, size_t errlen)
{
	char why[256], hint[96], s1[64], s2[64];
	if (!err || !errlen) {
		err = why;
		errlen = sizeof(why);
	}
	err[0] = '\0';
	if (!section || !name || !value) {
		snprintf(err, errlen, "section, key and value are all needed");
		return -EINVAL;
	}
	if (!find_section(section)) {
		suggest_section(section, hint, sizeof(hint));
		snprintf(err, errlen, "[%s] %s: unknown section%s", shown(section, s1, sizeof(s1)),
			 shown(name, s2, sizeof(s2)), hint);
		return -EINVAL;
	}
	const struct cfg_key *k = cfg_find(section, name);
	if (!k) {
		suggest_key(section, name, hint, sizeof(hint));
		snprintf(err, errlen, "[%s] %s: unknown key%s", section, shown(name, s2, sizeof(s2)), hint);
		return -EINVAL;
	}
	if (parse_value(k, value, cfg, why, sizeof(why)) < 0) {
		snprintf(err, errlen, "[%s] %s: %s", k->section, k->name, why);
		return -EINVAL;
	}
	return 0;
}

int cfg_set_assignment(struct tm_config *cfg, const char *assignment, char *err, size_t errlen)
{
	char buf[CFG_STR_MAX + 128];
	if (snprintf(buf, sizeof(buf), "%s", assignment) >= (int)sizeof(buf)) {
		snprintf(err, errlen, "%.40s...: too long", assignment);
		return -EINVAL;
	}
	char *dot = strchr(buf, '.'), *eq = strchr(buf, '=');
	if (!dot || !eq || dot > eq) {
		snprintf(err, errlen, "%s: expected SECTION.KEY=VALUE", assignment);
		return -EINVAL;
	}
	*dot = *eq = '\0';
	return cfg_set(cfg, buf, dot + 1, eq + 1, err, errlen);
}

static void print(const struct tm_config *cfg, FILE *out, bool documented)
{
	char val[CFG_STR_MAX + 32], range[128];
	for (EACH_KEY(k)) {
		if (starts_section(k_at))
			fprintf(out, "%s[%s]\n", k_at == keys() ? "" : "\n", k->section);
		else if (documented)
			fputc('\n', out);
		if (documented) {
			char what[160];
			switch (k->type) {
			case CFG_BOOL:
				snprintf(what, sizeof(what), "Boolean");
				break;
			case CFG_INT:
			case CFG_UINT:
			case CFG_DOUBLE:
				fmt_range(k, range, sizeof(range));
				snprintf(what, sizeof(what), "Range %s", range);
				break;
			case CFG_STRING:
				snprintf(what, sizeof(what), "Text, at most %zu characters", string_max(k));
				break;
			case CFG_ENUM:
				fmt_choices(k, range, sizeof(range), " | ");
				snprintf(what, sizeof(what), "One of %s", range);
				break;
			}
			fprintf(out, "# %s. %s. Reload: %s.\n", k->doc, what,
				k->reloadable ? "yes" : "no, restart");
		}
		format_value(cfg, k, val, sizeof(val));
		fprintf(out, "%s = %s\n", k->name, val);
	}
}

void cfg_print(const struct tm_config *cfg, FILE *out)
{
	print(cfg, out, false);
}

void cfg_print_documented(const struct tm_config *cfg, FILE *out)
{
	fprintf(out,
		"# tofmosaicd configuration: every key, with what it does, its range or\n"
		"# choices and whether a reload (SIGHUP, systemctl reload) changes it.\n"
		"#\n"
		"# \"key = value\" lines under [section] headers. A line that starts with '#'\n"
		"# or ';' is a comment, and so is the rest of a line from a ';' after a\n"
		"# blank. Lines are at most %d characters; indentation is ignored (there are\n"
		"# no continuation lines). Booleans: true|false, yes|no, on|off, 1|0.\n"
		"# Numbers are decimal. Unknown keys and bad values are errors.\n"
		"#\n"
		"# conf/tofmosaic.conf is this listing at the defaults, as printed by\n"
		"# cfg_print_documented() from the rows each room brings (src/config/keys.c\n"
		"# lists them); change the rows, not the file (tests/unit/test_config fails\n"
		"# when they differ).\n"
		"\n", LINE_MAX_CHARS);
	print(cfg, out, true);
}

static bool same(const struct tm_config *a, const struct tm_config *b, const struct cfg_key *k)
{
	const void *x = cfield(a, k), *y = cfield(b, k);
	if (k->type == CFG_STRING)
		return strncmp(x, y, k->size) == 0;
	if (k->type == CFG_DOUBLE) {
		double dx, dy;
		memcpy(&dx, x, sizeof(dx));
		memcpy(&dy, y, sizeof(dy));
		return dx == dy;
	}
	return memcmp(x, y, k->size) == 0;
}

int cfg_apply_reload(struct tm_config *running, const struct tm_config *next,
		     void (*warn)(const char *section, const char *name, void *ud), void *ud)
{
	int restart = 0;
	for (EACH_KEY(k)) {
		if (same(running, next, k))
			continue;
		if (k->reloadable) {
			memcpy(field(running, k), cfield(next, k), k->size);
		} else {
			restart++;
			if (warn)
				warn(k->section, k->name, ud);
		}
	}
	return restart;
}

/* --- the parser ---------------------------------------------------------- */

struct parser {
	struct tm_config cfg;           /* what the file makes of the defaults */
	const char *name;               /* of the file, for messages */
	FILE *f;                        /* read from f, or else from s */
	const char *s;
	int read_errno;
	int line;                       /* of the line inih is working on */
	bool pair;                      /* it should reach the handler */
	bool handled;                   /* it did */
	int first_unsplit;              /* the first key line inih could not split */
	const char *section;            /* the current known section, or NULL */
	bool skip;                      /* in a bad or unknown section: ignore keys */
	int set_line[CFG_MAX_KEYS];     /* where each key was set in this file */
	int nerrors;
	char *err;
	size_t errlen;
	cfg_error_fn each;
	void *ud;
	char buf[1024];                 /* one raw line, of which we keep this much */
};

static void add_error(struct parser *p, int line, const char *fmt, ...)
	__attribute__((format(printf, 3, 4)));

static void add_error(struct parser *p, int line, const char *fmt, ...)
{
	char msg[512];
	int len = line > 0 ? snprintf(msg, sizeof(msg), "%s:%d: ", p->name, line)
			   : snprintf(msg, sizeof(msg), "%s: ", p->name);
	if (len < 0 || (size_t)len >= sizeof(msg))
		len = 0;
	va_list ap;
	va_start(ap, fmt);
	vsnprintf(msg + len, sizeof(msg) - (size_t)len, fmt, ap);
	va_end(ap);
	if (p->nerrors++ == 0 && p->err && p->errlen)
		snprintf(p->err, p->errlen, "%s", msg);
	if (p->each)
		p->each(msg, p->ud);
}

/* The line inih just finished: a key line the handler never saw is one
 * inih could not split. */
static void end_line(struct parser *p)
{
	if (p->pair && !p->handled) {
		if (!p->first_unsplit)
			p->first_unsplit = p->line;
		add_error(p, p->line, "syntax error: expected 'key = value', '[section]' or a comment");
	}
	p->pair = p->handled = false;
}

static int next_char(struct parser *p)
{
	if (p->f) {
		int c = getc(p->f);
		if (c == EOF && ferror(p->f) && !p->read_errno)
			p->read_errno = errno ? errno : EIO;
		return c;
	}
	if (!*p->s)
		return EOF;
	return (unsigned char)*p->s++;
}

static char *skip_blanks(char *s)
{
	while (*s && isspace((unsigned char)*s))
		s++;
	return s;
}

/* A "[section]" line, which inih is not shown. */
static void section_line(struct parser *p, char *t)
{
	char sv[64], hint[96];
	char *close = strchr(t, ']');
	p->section = NULL;
	p->skip = true;
	if (!close) {
		add_error(p, p->line, "syntax error: no ']' after '['");
		return;
	}
	char *rest = skip_blanks(close + 1);
	if (*rest && *rest != ';' && *rest != '#') {
		add_error(p, p->line, "syntax error: text after ']'");
		return;
	}
	*close = '\0';
	char *name = skip_blanks(t + 1);
	for (char *e = name + strlen(name); e > name && isspace((unsigned char)e[-1]); e--)
		e[-1] = '\0';
	if (!*name) {
		add_error(p, p->line, "syntax error: empty section name");
		return;
	}
	const char *known = find_section(name);
	if (!known) {
		suggest_section(name, hint, sizeof(hint));
		add_error(p, p->line, "[%s]: unknown section%s", shown(name, sv, sizeof(sv)), hint);
		return;
	}
	p->section = known;
	p->skip = false;
}

/* inih's fgets: one line per call, as described at the top. */
static char *reader(char *str, int num, void *stream)
{
	struct parser *p = stream;
	size_t len = 0, keep = sizeof(p->buf) - 1;
	bool nul = false;
	int c;

	end_line(p);
	while ((c = next_char(p)) != EOF && c != '\n') {
		if (len < keep)
			p->buf[len] = (char)c;
		nul |= c == '\0';
		len++;
	}
	if (c == EOF && len == 0)
		return NULL;
	p->line++;
	if (len <= keep && len > 0 && p->buf[len - 1] == '\r')
		len--;
	p->buf[len < keep ? len : keep] = '\0';

	char *t = p->buf;
	if (p->line == 1 && len >= 3 && memcmp(t, "\xEF\xBB\xBF", 3) == 0) {
		t += 3;
		len -= 3;
	}
	size_t limit = num > 3 ? (size_t)num - 3 : 0;
	if (limit > LINE_MAX_CHARS)
		limit = LINE_MAX_CHARS;
	str[0] = '\0';
	if (len > limit || nul) {
		if (nul)
			add_error(p, p->line, "NUL byte in line");
		else
			add_error(p, p->line, "line too long (%zu characters; at most %zu)", len, limit);
		if (*skip_blanks(t) == '[') {	/* a section we cannot read: ignore its keys */
			p->section = NULL;
			p->skip = true;
		}
		return str;
	}
	t = skip_blanks(t);
	if (*t == '[') {
		section_line(p, t);
		return str;
	}
	if (*t && *t != ';' && *t != '#')
		p->pair = true;
	memcpy(str, t, strlen(t) + 1);
	return str;
}

static void where_key_lives(const char *name, char *buf, size_t n)
{
	size_t len = 0;
	buf[0] = '\0';
	for (EACH_KEY(k)) {
		if (strcmp(k->name, name) != 0)
			continue;
		int w = snprintf(buf + len, n - len, "%s[%s]", len ? " or " : " (it belongs in ",
				 k->section);
		if (w < 0 || (size_t)w >= n - len)
			return;
		len += (size_t)w;
	}
	if (len && len + 1 < n)
		memcpy(buf + len, ")", 2);
}

static int handler(void *user, const char *section, const char *name, const char *value)
{
	struct parser *p = user;
	char why[256], hint[96], sv[64];
	(void)section;	/* ours, tracked in the reader, is the one we trust */

	p->handled = true;
	if (p->skip)
		return 1;
	if (!*name) {
		add_error(p, p->line, "syntax error: no key before '='");
		return 1;
	}
	if (!p->section) {
		where_key_lives(name, hint, sizeof(hint));
		add_error(p, p->line, "%s: key outside any section%s", shown(name, sv, sizeof(sv)), hint);
		return 1;
	}
	size_t i = 0;
	const struct cfg_key *k = NULL;
	for (EACH_KEY(c))
		if (strcmp(c->section, p->section) == 0 && strcmp(c->name, name) == 0) {
			k = c;
			i = (size_t)(c_at - keys());
			break;
		}
	if (!k) {
		suggest_key(p->section, name, hint, sizeof(hint));
		add_error(p, p->line, "[%s] %s: unknown key%s", p->section, shown(name, sv, sizeof(sv)),
			  hint);
		return 1;
	}
	if (p->set_line[i]) {
		add_error(p, p->line, "[%s] %s: duplicate key (first set on line %d)", k->section,
			  k->name, p->set_line[i]);
		return 1;
	}
	p->set_line[i] = p->line;
	if (parse_value(k, value, &p->cfg, why, sizeof(why)) < 0)
		add_error(p, p->line, "[%s] %s: %s", k->section, k->name, why);
	return 1;	/* we count errors ourselves; inih's count would stop at one */
}

static int run(struct parser *p, struct tm_config *cfg, int *nerrors)
{
	if (p->err && p->errlen)
		p->err[0] = '\0';
	cfg_defaults(&p->cfg);
	int rv = ini_parse_stream(reader, p, handler, p);
	end_line(p);
	int ret = 0;
	if (rv > 0 && rv != p->first_unsplit)	/* inih's first error must be ours */
		add_error(p, rv, "syntax error: inih could not parse this line");
	if (rv == -2) {
		add_error(p, 0, "out of memory");
		ret = -ENOMEM;
	} else if (p->read_errno) {
		add_error(p, 0, "read failed: %s", strerror(p->read_errno));
		ret = -p->read_errno;
	} else if (p->nerrors) {
		ret = -EINVAL;
	}
	if (nerrors)
		*nerrors = p->nerrors;
	if (ret == 0)
		memcpy(cfg, &p->cfg, sizeof(*cfg));
	return ret;
}

int cfg_load_string_each(struct tm_config *cfg, const char *text, const char *name,
			 cfg_error_fn each, void *ud, char *err, size_t errlen, int *nerrors)
{
	struct parser *p = calloc(1, sizeof(*p));
	if (!p) {
		if (err && errlen)
			snprintf(err, errlen, "%s: out of memory", name ? name : "(string)");
		if (nerrors)
			*nerrors = 1;
		return -ENOMEM;
	}
	p->name = name ? name : "(string)";
	p->s = text ? text : "";
	p->err = err;
	p->errlen = errlen;
	p->each = each;
	p->ud = ud;
	int ret = run(p, cfg, nerrors);
	free(p);
	return ret;
}

int cfg_load_each(struct tm_config *cfg, const char *path, cfg_error_fn each, void *ud,
		  char *err, size_t errlen, int *nerrors)
{
	FILE *f = fopen(path, "re");
	if (!f) {
		int e = errno;
		char msg[512];
		snprintf(msg, sizeof(msg), "%s: %s", path, strerror(e));
		if (err && errlen)
			snprintf(err, errlen, "%s", msg);
		if (each)
			each(msg, ud);
		if (nerrors)
			*nerrors = 1;
		return -e;
	}
	struct parser *p = calloc(1, sizeof(*p));
	if (!p) {
		fclose(f);
		if (err && errlen)
			snprintf(err, errlen, "%s: out of memory", path);
		if (nerrors)
			*nerrors = 1;
		return -ENOMEM;
	}
	p->name = path;
	p->f = f;
	p->err = err;
	p->errlen = errlen;
	p->each = each;
	p->ud = ud;
	int ret = run(p, cfg, nerrors);
	free(p);
	fclose(f);
	return ret;
}

int cfg_load(struct tm_config *cfg, const char *path, char *err, size_t errlen, int *nerrors)
{
	return cfg_load_each(cfg, path, NULL, NULL, err, errlen, nerrors);
}

int cfg_load_string(struct tm_config *cfg, const char *text, const char *name,
		    char *err, size_t errlen, int *nerrors)
{
	return cfg_load_string_each(cfg, text, name, NULL, NULL, err, errlen, nerrors);
}

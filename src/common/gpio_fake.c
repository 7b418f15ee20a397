/* gpio_fake.c - a fake GPIO chip behind the same seam, for tests: the
 * kernels we run on have neither gpio-mockup nor gpio-sim.
 *
 * A fake chip is found by name in a process-wide registry and shared by
 * every open of that name (refcounted), so a test opens it too and drives
 * the wires. Each requested edge line gets a non-blocking pipe: an edge
 * writes one event record to it and the line's fd is the read end, so the
 * event loop polls a real fd exactly as for a kernel line. Outputs record
 * every change with its CLOCK_MONOTONIC time (what the pulse-timing bench
 * measures) and call an optional hook, through which a test's model of a
 * motor answers with the home switch.
 *
 * Threads: any thread may call in (the stepper's pulse thread sets lines
 * while the main thread reads the button); one mutex per chip guards its
 * state, and the output hook runs without it so that it may drive inputs.
 * A control file ("fake:NAME:PATH") is read by a thread of its own. */
#include <ctype.h>
#include <errno.h>
#include <fcntl.h>
#include <poll.h>
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/eventfd.h>
#include <time.h>
#include <unistd.h>

#include "common/gpio_private.h"
#include "tofmosaic/common/clock.h"

struct fake_line {
	int level;                /* physical */
	bool driven;              /* a test set the level; else the bias decides */
	bool requested, output, active_low;
	enum gpio_edge edge;
	int pipe[2];
};

struct fake_chip {
	struct fake_chip *next;
	char name[64];
	int refs;
	pthread_mutex_t lock;
	struct fake_line lines[GPIO_FAKE_LINES];
	struct gpio_fake_edge *edges;
	size_t nedges, capedges;
	gpio_fake_output_fn hook;
	void *hook_ud;
	struct gpio_chip *hook_chip;
	/* the control file reader, and the handle it drives through (any
	 * caller's handle may be closed before the last one) */
	struct gpio_chip self;
	pthread_t ctl_thread;
	bool ctl_running;
	int ctl_fd, ctl_stop;
};

static pthread_mutex_t registry_lock = PTHREAD_MUTEX_INITIALIZER;
static struct fake_chip *registry;

static struct fake_chip *fc(struct gpio_chip *c)
{
	return c->impl;
}

static int fake_chip_open(struct gpio_chip *c, const char *name)
{
	pthread_mutex_lock(&registry_lock);
	struct fake_chip *f = registry;
	while (f && strcmp(f->name, name) != 0)
		f = f->next;
	if (!f) {
		f = calloc(1, sizeof(*f));
		if (!f) {
			pthread_mutex_unlock(&registry_lock);
			return -ENOMEM;
		}
		snprintf(f->name, sizeof(f->name), "%s", name);
		pthread_mutex_init(&f->lock, NULL);
		for (int i = 0; i < GPIO_FAKE_LINES; i++)
			f->lines[i].pipe[0] = f->lines[i].pipe[1] = -1;
		f->ctl_fd = f->ctl_stop = -1;
		f->self = (struct gpio_chip){ .ops = &gpio_fake_ops, .impl = f, .nlines = GPIO_FAKE_LINES };
		f->next = registry;
		registry = f;
	}
	f->refs++;
	pthread_mutex_unlock(&registry_lock);
	c->impl = f;
	snprintf(c->name, sizeof(c->name), "fake-%.20s", name);
	snprintf(c->label, sizeof(c->label), "fake:%.40s", name);
	c->nlines = GPIO_FAKE_LINES;
	return 0;
}

static void fake_chip_close(struct gpio_chip *c)
{
	struct fake_chip *f = fc(c);
	pthread_mutex_lock(&registry_lock);
	bool last = --f->refs == 0;
	if (last) {
		struct fake_chip **pp = &registry;
		while (*pp != f)
			pp = &(*pp)->next;
		*pp = f->next;
	}
	pthread_mutex_lock(&f->lock);
	if (f->hook_chip == c)
		f->hook = NULL;
	pthread_mutex_unlock(&f->lock);
	pthread_mutex_unlock(&registry_lock);
	if (!last)
		return;
	if (f->ctl_running) {
		uint64_t one = 1;
		(void)!write(f->ctl_stop, &one, sizeof(one));
		pthread_join(f->ctl_thread, NULL);
	}
	if (f->ctl_fd >= 0)
		close(f->ctl_fd);
	if (f->ctl_stop >= 0)
		close(f->ctl_stop);
	pthread_mutex_destroy(&f->lock);
	free(f->edges);
	free(f);
}

static int fake_find_line(struct gpio_chip *c, const char *name)
{
	unsigned off;
	if (strncmp(name, "GPIO", 4) == 0 && gpio_parse_offset(name + 4, &off) == 0 && off < GPIO_FAKE_LINES)
		return (int)off;
	return -ENOENT;
}

static int fake_request(struct gpio_line *l, const struct gpio_line_config *lc)
{
	struct fake_chip *f = fc(l->chip);
	int rc = 0;
	pthread_mutex_lock(&f->lock);
	struct fake_line *fl = &f->lines[l->offset];
	if (fl->requested) {
		rc = -EBUSY;
		goto out;
	}
	if (lc->dir == GPIO_INPUT && lc->edge != GPIO_EDGE_NONE) {
		if (pipe2(fl->pipe, O_NONBLOCK | O_CLOEXEC) < 0) {
			rc = -errno;
			goto out;
		}
		l->fd = fl->pipe[0];
	}
	fl->requested = true;
	fl->output = lc->dir == GPIO_OUTPUT;
	fl->active_low = lc->active_low;
	fl->edge = lc->dir == GPIO_INPUT ? lc->edge : GPIO_EDGE_NONE;
	if (fl->output)
		fl->level = (lc->initial ? 1 : 0) ^ fl->active_low;
	else if (!fl->driven)
		fl->level = lc->bias == GPIO_BIAS_PULL_UP;
	/* like libgpiod 1.6, the fake cannot debounce: the caller does */
	l->kernel_debounce = false;
	l->impl = fl;
out:
	pthread_mutex_unlock(&f->lock);
	return rc;
}

static void fake_release(struct gpio_line *l)
{
	struct fake_chip *f = fc(l->chip);
	pthread_mutex_lock(&f->lock);
	struct fake_line *fl = l->impl;
	for (int i = 0; i < 2; i++) {
		if (fl->pipe[i] >= 0)
			close(fl->pipe[i]);
		fl->pipe[i] = -1;
	}
	fl->requested = fl->output = false;
	fl->edge = GPIO_EDGE_NONE;
	pthread_mutex_unlock(&f->lock);
}

static int record(struct fake_chip *f, unsigned offset, int level, int64_t t)
{
	if (f->nedges == f->capedges) {
		size_t cap = f->capedges ? 2 * f->capedges : 4096;
		struct gpio_fake_edge *e = realloc(f->edges, cap * sizeof(*e));
		if (!e)
			return -ENOMEM;
		f->edges = e;
		f->capedges = cap;
	}
	f->edges[f->nedges++] = (struct gpio_fake_edge){ offset, level, t };
	return 0;
}

static int fake_set(struct gpio_line *l, int value)
{
	struct fake_chip *f = fc(l->chip);
	struct fake_line *fl = l->impl;
	int64_t t = clock_mono_ns();
	pthread_mutex_lock(&f->lock);
	int level = (value ? 1 : 0) ^ fl->active_low, rc = 0;
	bool changed = level != fl->level;
	if (changed) {
		fl->level = level;
		rc = record(f, l->offset, level, t);
	}
	gpio_fake_output_fn hook = f->hook;
	void *ud = f->hook_ud;
	struct gpio_chip *hc = f->hook_chip;
	pthread_mutex_unlock(&f->lock);
	if (changed && hook)
		hook(hc, l->offset, level, t, ud);
	return rc;
}

static int fake_get(struct gpio_line *l)
{
	struct fake_chip *f = fc(l->chip);
	struct fake_line *fl = l->impl;
	pthread_mutex_lock(&f->lock);
	int v = fl->level ^ fl->active_low;
	pthread_mutex_unlock(&f->lock);
	return v;
}

static int fake_read_event(struct gpio_line *l, struct gpio_event *ev)
{
	ssize_t n = read(l->fd, ev, sizeof(*ev));
	if (n == (ssize_t)sizeof(*ev))
		return 1;
	if (n < 0 && errno == EAGAIN)
		return 0;
	return n < 0 ? -errno : -EIO;
}

const struct gpio_ops gpio_fake_ops = {
	.name = "fake",
	.chip_open = fake_chip_open,
	.chip_close = fake_chip_close,
	.find_line = fake_find_line,
	.request = fake_request,
	.release = fake_release,
	.set = fake_set,
	.get = fake_get,
	.read_event = fake_read_event,
};

/* --- what tests call -------------------------------------------------------- */

int gpio_fake_drive(struct gpio_chip *c, unsigned offset, int level, int64_t t_ns)
{
	if (!gpio_chip_is_fake(c))
		return -ENOTSUP;
	if (offset >= GPIO_FAKE_LINES)
		return -EINVAL;
	struct fake_chip *f = fc(c);
	int rc = 0;
	level = level ? 1 : 0;
	pthread_mutex_lock(&f->lock);
	struct fake_line *fl = &f->lines[offset];
	if (fl->output) {
		rc = -EBUSY;   /* a wire does not win against a driven output */
		goto out;
	}
	fl->driven = true;
	if (fl->level == level)
		goto out;
	fl->level = level;
	bool rising = (level ^ fl->active_low) == 1;
	if (fl->edge == GPIO_EDGE_BOTH || (fl->edge == GPIO_EDGE_RISING && rising) ||
	    (fl->edge == GPIO_EDGE_FALLING && !rising)) {
		struct gpio_event ev = { .rising = rising, .t_ns = t_ns > 0 ? t_ns : clock_mono_ns() };
		/* a full pipe loses the event, as a kernel's full kfifo does */
		if (write(fl->pipe[1], &ev, sizeof(ev)) != (ssize_t)sizeof(ev))
			rc = -EOVERFLOW;
	}
out:
	pthread_mutex_unlock(&f->lock);
	return rc;
}

int gpio_fake_level(struct gpio_chip *c, unsigned offset)
{
	if (!gpio_chip_is_fake(c) || offset >= GPIO_FAKE_LINES)
		return -EINVAL;
	struct fake_chip *f = fc(c);
	pthread_mutex_lock(&f->lock);
	int v = f->lines[offset].level;
	pthread_mutex_unlock(&f->lock);
	return v;
}

long gpio_fake_edges(struct gpio_chip *c, int offset, struct gpio_fake_edge **out)
{
	*out = NULL;
	if (!gpio_chip_is_fake(c))
		return -EINVAL;
	struct fake_chip *f = fc(c);
	pthread_mutex_lock(&f->lock);
	struct gpio_fake_edge *e = malloc((f->nedges + 1) * sizeof(*e));
	long n = 0;
	if (e) {
		for (size_t i = 0; i < f->nedges; i++)
			if (offset < 0 || f->edges[i].offset == (unsigned)offset)
				e[n++] = f->edges[i];
	}
	pthread_mutex_unlock(&f->lock);
	if (!e)
		return -ENOMEM;
	*out = e;
	return n;
}

void gpio_fake_clear_edges(struct gpio_chip *c)
{
	struct fake_chip *f = fc(c);
	pthread_mutex_lock(&f->lock);
	f->nedges = 0;
	pthread_mutex_unlock(&f->lock);
}

void gpio_fake_on_output(struct gpio_chip *c, gpio_fake_output_fn fn, void *ud)
{
	struct fake_chip *f = fc(c);
	pthread_mutex_lock(&f->lock);
	f->hook = fn;
	f->hook_ud = ud;
	f->hook_chip = c;
	pthread_mutex_unlock(&f->lock);
}

/* The next blank-separated word of *p into w (at most n - 1 chars). */
static bool word(const char **p, char *w, size_t n)
{
	const char *s = *p;
	while (*s == ' ' || *s == '\t')
		s++;
	size_t len = 0;
	while (s[len] && s[len] != ' ' && s[len] != '\t' && s[len] != '\n' && s[len] != '\r')
		len++;
	if (!len || len >= n)
		return false;
	memcpy(w, s, len);
	w[len] = '\0';
	*p = s + len;
	return true;
}

static bool rest_blank(const char *p)
{
	for (; *p; p++)
		if (!isspace((unsigned char)*p))
			return false;
	return true;
}

int gpio_fake_command(struct gpio_chip *c, const char *cmd, int *sleep_ms, char *err, size_t errlen)
{
	char verb[16], a[64], b[16];
	const char *p = cmd;
	*sleep_ms = 0;
	while (isspace((unsigned char)*p))
		p++;
	if (!*p || *p == '#')
		return 0;
	if (!word(&p, verb, sizeof(verb))) {
		snprintf(err, errlen, "expected 'drive LINE LEVEL' or 'sleep MS'");
		return -EINVAL;
	}
	if (strcmp(verb, "sleep") == 0) {
		unsigned ms;
		if (!word(&p, a, sizeof(a)) || !rest_blank(p) || gpio_parse_offset(a, &ms) < 0) {
			/* gpio_parse_offset takes 0..1023; longer waits are written as several */
			snprintf(err, errlen, "sleep: expected a whole number of milliseconds below 1024");
			return -EINVAL;
		}
		*sleep_ms = (int)ms;
		return 0;
	}
	if (strcmp(verb, "drive") != 0) {
		snprintf(err, errlen, "unknown command (drive, sleep)");
		return -EINVAL;
	}
	if (!word(&p, a, sizeof(a)) || !word(&p, b, sizeof(b)) || !rest_blank(p) ||
	    (strcmp(b, "0") != 0 && strcmp(b, "1") != 0)) {
		snprintf(err, errlen, "drive: expected 'drive LINE 0|1'");
		return -EINVAL;
	}
	unsigned off;
	int found;
	if (gpio_parse_offset(a, &off) == 0)
		found = off < GPIO_FAKE_LINES ? (int)off : -ENOENT;
	else
		found = fake_find_line(c, a);
	if (found < 0) {
		snprintf(err, errlen, "drive: no line '%.32s' on the fake chip (0..%d or GPIO0..GPIO%d)", a,
			 GPIO_FAKE_LINES - 1, GPIO_FAKE_LINES - 1);
		return -EINVAL;
	}
	int rc = gpio_fake_drive(c, (unsigned)found, b[0] == '1', 0);
	if (rc == -EBUSY) {
		snprintf(err, errlen, "drive: line %d is an output", found);
		return -EINVAL;
	}
	return 0;
}

/* Reads commands from the control file until EOF or the chip's last close.
 * A FIFO is opened read-write so that it neither blocks the open nor ends
 * when one writer closes. Bad commands go to stderr: there is no caller. */
static void *ctl_main(void *arg)
{
	struct fake_chip *f = arg;
	struct gpio_chip *c = &f->self;
	char buf[4096];
	size_t len = 0;
	for (;;) {
		struct pollfd p[2] = { { f->ctl_fd, POLLIN, 0 }, { f->ctl_stop, POLLIN, 0 } };
		if (poll(p, 2, -1) < 0) {
			if (errno == EINTR)
				continue;
			break;
		}
		if (p[1].revents)
			break;
		ssize_t n = read(f->ctl_fd, buf + len, sizeof(buf) - 1 - len);
		if (n <= 0) {
			if (n < 0 && (errno == EINTR || errno == EAGAIN))
				continue;
			break;
		}
		len += (size_t)n;
		buf[len] = '\0';
		char *nl;
		while ((nl = strchr(buf, '\n'))) {
			*nl = '\0';
			char err[160];
			int ms = 0;
			if (gpio_fake_command(c, buf, &ms, err, sizeof(err)) < 0)
				fprintf(stderr, "gpio fake %s: '%s': %s, ignoring\n", f->name, buf, err);
			if (ms > 0) {
				/* the stop eventfd cuts a wait short */
				struct pollfd s = { f->ctl_stop, POLLIN, 0 };
				if (poll(&s, 1, ms) > 0)
					goto done;
			}
			len -= (size_t)(nl + 1 - buf);
			memmove(buf, nl + 1, len + 1);
		}
		if (len == sizeof(buf) - 1)
			len = 0;   /* a line longer than the buffer: dropped */
	}
done:
	return NULL;
}

int gpio_fake_attach_control(struct gpio_chip *c, const char *path)
{
	struct fake_chip *f = fc(c);
	if (f->ctl_running)
		return -EBUSY;
	int fd = open(path, O_RDWR | O_CLOEXEC | O_NONBLOCK);
	if (fd < 0 && errno == EISDIR)
		return -EISDIR;
	if (fd < 0)
		fd = open(path, O_RDONLY | O_CLOEXEC | O_NONBLOCK);
	if (fd < 0)
		return -errno;
	int stop = eventfd(0, EFD_CLOEXEC);
	if (stop < 0) {
		int rc = -errno;
		close(fd);
		return rc;
	}
	f->ctl_fd = fd;
	f->ctl_stop = stop;
	int rc = pthread_create(&f->ctl_thread, NULL, ctl_main, f);
	if (rc) {
		close(fd);
		close(stop);
		f->ctl_fd = f->ctl_stop = -1;
		return -rc;
	}
	f->ctl_running = true;
	return 0;
}

/* libmesasr_standin.c - a stand-in for MESA's libmesasr: the functions
 * src/camera/sr4k.c calls, with the SDK's signatures, serving recorded
 * frames and failing on demand. Built as build/tests/libmesasr.so, and once
 * more without SR_CoordTrfFlt as build/tests/libmesasr_nocoord.so (the
 * missing-symbol case).
 *
 * Frames are bdat recordings (../shared/data/sr4000/README.md: float32 z,
 * x, y [m] in the camera's own axes, then uint16 amplitude and confidence,
 * 176 x 144): MESASR_STANDIN_DATA names one file, a directory whose *.bdat
 * are served in name order, or several of either joined by ':'. Each
 * acquire serves the next frame (round robin). From a recording the stand-in
 * works as the camera does: the radial distance becomes the 16-bit raw
 * distance (0xFFFF = the non-ambiguity range of the modulation set, wrapping
 * beyond it; 0 below the amplitude threshold or where the recording has no
 * reading), and SR_CoordTrfFlt turns the raw distance back into x, y, z
 * along each pixel's recorded ray. The confidence map is served only with
 * AM_CONF_MAP.
 *
 * Failures on demand (environment variables, read at each call):
 *   MESASR_STANDIN_OPEN_FAIL=1        SR_OpenUSB / SR_OpenETH find no camera
 *   MESASR_STANDIN_PRESENT_FILE=PATH  the camera is plugged in only while PATH
 *                                     exists: open fails and acquire fails at
 *                                     once (as an unplugged USB device does)
 *                                     while it is absent
 *   MESASR_STANDIN_UNPLUG_AFTER=N     after N good acquires the camera is
 *                                     unplugged (PATH above removed, if set);
 *                                     once per process: the variable is then
 *                                     cleared, so that a replugged camera
 *                                     stays
 *   MESASR_STANDIN_TIMEOUTS=K         the next K acquires each wait the
 *                                     SR_SetTimeout time and fail, as a
 *                                     camera that does not answer (the
 *                                     variable counts down to 0)
 *   MESASR_STANDIN_TIMEOUT_AFTER=N    after N good acquires (counted per
 *                                     process) the next one times out, once:
 *                                     the variable is then cleared
 *   MESASR_STANDIN_TIMEOUT_COUNT=K    ... the next K (default 1) time out
 *   MESASR_STANDIN_SERIAL=N           the camera's serial (default 0x4000002f)
 * The stand-in is test code: it trusts its environment but checks the
 * recordings' size. */
#include <dirent.h>
#include <errno.h>
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

#define W 176
#define H 144
#define N (W * H)
#define BDAT_SIZE ((size_t)N * 16)
#define MAX_FRAMES 64
#define SR_API __attribute__((visibility("default")))

typedef struct sr_device *SRCAM;

typedef struct {
	int img_type, data_type;
	void *data;
	unsigned short width, height;
} ImgEntry;

struct rec {
	float ray[N][3];         /* unit ray per pixel, camera axes; 0 where no reading */
	double range[N];         /* [m] radial, 0 where no reading */
	uint16_t amp[N], conf[N];
};

struct sr_device {
	struct rec *frames;
	int nframes, next;
	int mode, freq, timeout_ms;
	unsigned short amp_threshold;
	uint16_t dist[N], amp[N], conf[N];
	double nar;              /* of the current acquisition */
	ImgEntry list[3];
	unsigned char int_time;
};

static long acquires;       /* good acquires in this process (MESASR_STANDIN_UNPLUG_AFTER) */

static const double freq_mhz[] = { 40, 30, 21, 20, 19, 60, 15, 10, 29, 31, 14.5, 15.5 };

static long env_long(const char *name, long def)
{
	const char *v = getenv(name);
	return v && *v ? strtol(v, NULL, 0) : def;
}

static int plugged(void)
{
	const char *p = getenv("MESASR_STANDIN_PRESENT_FILE");
	return !p || !*p || access(p, F_OK) == 0;
}

static int load_bdat(const char *path, struct rec *r)
{
	FILE *f = fopen(path, "rb");
	if (!f)
		return -1;
	static unsigned char buf[BDAT_SIZE + 1];
	size_t got = fread(buf, 1, sizeof(buf), f);
	fclose(f);
	if (got != BDAT_SIZE) {
		fprintf(stderr, "libmesasr stand-in: %s: %zu bytes, not a bdat frame\n", path, got);
		return -1;
	}
	const float *z = (const float *)buf, *x = z + N, *y = x + N;
	const uint16_t *a = (const uint16_t *)(y + N), *c = a + N;
	for (int i = 0; i < N; i++) {
		double rr = sqrt((double)x[i] * x[i] + (double)y[i] * y[i] + (double)z[i] * z[i]);
		int ok = isfinite(rr) && z[i] > 0 && rr > 0;
		r->range[i] = ok ? rr : 0;
		r->ray[i][0] = ok ? (float)(x[i] / rr) : 0;
		r->ray[i][1] = ok ? (float)(y[i] / rr) : 0;
		r->ray[i][2] = ok ? (float)(z[i] / rr) : 0;
		r->amp[i] = a[i];
		r->conf[i] = c[i];
	}
	return 0;
}

static int by_name(const void *a, const void *b)
{
	return strcmp(*(char *const *)a, *(char *const *)b);
}

/* Adds the frames of one file or directory; -1 on any error. */
static int add_source(struct sr_device *d, const char *src)
{
	DIR *dir = opendir(src);
	if (!dir) {
		if (d->nframes == MAX_FRAMES || load_bdat(src, &d->frames[d->nframes]) < 0)
			return -1;
		d->nframes++;
		return 0;
	}
	char *names[MAX_FRAMES];
	int n = 0, rc = 0;
	struct dirent *e;
	while ((e = readdir(dir)) && n < MAX_FRAMES) {
		size_t l = strlen(e->d_name);
		if (l > 5 && strcmp(e->d_name + l - 5, ".bdat") == 0)
			names[n++] = strdup(e->d_name);
	}
	closedir(dir);
	qsort(names, (size_t)n, sizeof(names[0]), by_name);
	for (int i = 0; i < n; i++) {
		char path[4096];
		snprintf(path, sizeof(path), "%s/%s", src, names[i]);
		if (rc == 0 && (d->nframes == MAX_FRAMES || load_bdat(path, &d->frames[d->nframes]) < 0))
			rc = -1;
		else if (rc == 0)
			d->nframes++;
		free(names[i]);
	}
	return n == 0 ? -1 : rc;
}

static int open_common(SRCAM *cam)
{
	*cam = NULL;
	if (env_long("MESASR_STANDIN_OPEN_FAIL", 0) || !plugged()) {
		/* as MESA's library does at every open that finds nothing */
		fprintf(stderr, "libmesasr stand-in: usb_open: no SwissRanger on the bus\n");
		fprintf(stderr, "libmesasr stand-in: SR_Open failed\n");
		return -1;
	}
	const char *data = getenv("MESASR_STANDIN_DATA");
	if (!data || !*data) {
		fprintf(stderr, "libmesasr stand-in: MESASR_STANDIN_DATA names no recording\n");
		return -1;
	}
	struct sr_device *d = calloc(1, sizeof(*d));
	if (!d || !(d->frames = calloc(MAX_FRAMES, sizeof(struct rec))))
		goto fail;
	char *copy = strdup(data), *save = NULL;
	int rc = copy ? 0 : -1;
	for (char *tok = copy ? strtok_r(copy, ":", &save) : NULL; tok && rc == 0; tok = strtok_r(NULL, ":", &save))
		rc = add_source(d, tok);
	free(copy);
	if (rc < 0 || d->nframes == 0) {
		fprintf(stderr, "libmesasr stand-in: cannot read the recordings in %s\n", data);
		goto fail;
	}
	d->freq = 1; /* MF_30MHz, the SR4000's default */
	d->timeout_ms = 3000;
	*cam = d;
	return 1;
fail:
	if (d)
		free(d->frames);
	free(d);
	return -1;
}

SR_API int SR_OpenUSB(SRCAM *cam, unsigned int serial)
{
	if (serial && serial != (unsigned)env_long("MESASR_STANDIN_SERIAL", 0x4000002f)) {
		*cam = NULL;
		return -1;
	}
	return open_common(cam);
}

SR_API int SR_OpenETH(SRCAM *cam, const char *addr)
{
	return open_common(cam);
}

SR_API int SR_Close(SRCAM d)
{
	if (!d)
		return -1;
	free(d->frames);
	free(d);
	return 0;
}

SR_API int SR_SetMode(SRCAM d, int mode)
{
	d->mode = mode;
	return 0;
}

SR_API void SR_SetTimeout(SRCAM d, int ms)
{
	d->timeout_ms = ms;
}

SR_API int SR_SetIntegrationTime(SRCAM d, unsigned char t)
{
	d->int_time = t;
	return 0;
}

SR_API int SR_SetAutoExposure(SRCAM d, unsigned char min, unsigned char max, unsigned char pct, unsigned char des)
{
	return 0;
}

SR_API int SR_SetAmplitudeThreshold(SRCAM d, unsigned short v)
{
	d->amp_threshold = v;
	return 0;
}

SR_API int SR_SetModulationFrequency(SRCAM d, int f)
{
	if (f < 0 || f >= (int)(sizeof(freq_mhz) / sizeof(freq_mhz[0])))
		return -1;
	d->freq = f;
	return 0;
}

SR_API unsigned int SR_ReadSerial(SRCAM d)
{
	return (unsigned)env_long("MESASR_STANDIN_SERIAL", 0x4000002f);
}

SR_API int SR_GetDeviceString(SRCAM d, char *buf, int len)
{
	return snprintf(buf, (size_t)len,
			"VendorID:0x1ad2, ProductID:0x0075, Manufacturer:'MESA Imaging', Product:'SR4000 (stand-in)'");
}

SR_API unsigned int SR_GetRows(SRCAM d)
{
	return H;
}

SR_API unsigned int SR_GetCols(SRCAM d)
{
	return W;
}

SR_API int SR_Acquire(SRCAM d)
{
	long timeouts = env_long("MESASR_STANDIN_TIMEOUTS", 0);
	long tafter = env_long("MESASR_STANDIN_TIMEOUT_AFTER", -1);
	if (tafter >= 0 && acquires >= tafter) {
		unsetenv("MESASR_STANDIN_TIMEOUT_AFTER");
		timeouts = env_long("MESASR_STANDIN_TIMEOUT_COUNT", 1);
	}
	if (timeouts > 0) {
		char left[24];
		snprintf(left, sizeof(left), "%ld", timeouts - 1);
		setenv("MESASR_STANDIN_TIMEOUTS", left, 1);
		struct timespec ts = { d->timeout_ms / 1000, (long)(d->timeout_ms % 1000) * 1000000L };
		nanosleep(&ts, NULL);
		return -1;
	}
	long after = env_long("MESASR_STANDIN_UNPLUG_AFTER", -1);
	if (after >= 0 && acquires >= after) {
		const char *p = getenv("MESASR_STANDIN_PRESENT_FILE");
		if (p && *p)
			unlink(p);
		unsetenv("MESASR_STANDIN_UNPLUG_AFTER");
		return -1;
	}
	if (!plugged())
		return -1;
	acquires++;
	const struct rec *r = &d->frames[d->next];
	d->next = (d->next + 1) % d->nframes;
	d->nar = 299792458.0 / (2.0 * freq_mhz[d->freq] * 1e6);
	for (int i = 0; i < N; i++) {
		double m = r->range[i] > 0 ? fmod(r->range[i], d->nar) : 0;
		long raw = lround(m / d->nar * 65535.0);
		d->dist[i] = (uint16_t)(r->range[i] > 0 && r->amp[i] >= d->amp_threshold ? (raw > 65535 ? 65535 : raw) : 0);
		d->amp[i] = r->amp[i];
		d->conf[i] = r->conf[i];
	}
	/* the rays of the frame just served, for SR_CoordTrfFlt */
	d->list[0] = (ImgEntry){ 0, 3, d->dist, W, H };
	d->list[1] = (ImgEntry){ 1, 3, d->amp, W, H };
	d->list[2] = (ImgEntry){ 8, 3, d->conf, W, H };
	return (int)(3 * N * sizeof(uint16_t));
}

SR_API int SR_GetImageList(SRCAM d, ImgEntry **list)
{
	*list = d->list;
	return (d->mode & 0x0100) ? 3 : 2;
}

#ifndef STANDIN_WITHOUT_COORDTRF
SR_API int SR_CoordTrfFlt(SRCAM d, float *x, float *y, float *z, int px, int py, int pz)
{
	/* the frame served last is the one before next */
	const struct rec *r = &d->frames[(d->next + d->nframes - 1) % d->nframes];
	for (int i = 0; i < N; i++) {
		double m = d->dist[i] / 65535.0 * d->nar;
		*(float *)((char *)x + (size_t)i * (size_t)px) = (float)(m * r->ray[i][0]);
		*(float *)((char *)y + (size_t)i * (size_t)py) = (float)(m * r->ray[i][1]);
		*(float *)((char *)z + (size_t)i * (size_t)pz) = (float)(m * r->ray[i][2]);
	}
	return 0;
}
#endif

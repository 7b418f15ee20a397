/* sr4k.c - the real SR4000 through MESA's libmesasr.
 *
 * The library is opened at run time with dlopen ([sr4k] library), so the
 * build needs neither it nor its header: the few types and signatures used
 * are declared below from the SDK's libMesaSR.h and definesSR.h. A library
 * or a symbol that is missing fails create with one sentence naming it
 * (errno ELIBACC and ELIBBAD; no camera is ENODEV).
 *
 * A grab is SR_Acquire (which blocks for the exposure and the transfer,
 * bounded by SR_SetTimeout), SR_GetImageList (distance, amplitude and, with
 * AM_CONF_MAP, confidence: 16-bit each) and SR_CoordTrfFlt (x, y, z in
 * metres per pixel, z along the optical axis). What the frame gets:
 *
 *  - depth = z in mm; 0 where the amplitude has bit 15 set (saturated), the
 *    raw distance is 0 (below the amplitude threshold, or no return), z is
 *    not finite, nearer than TM_MIN_DEPTH_M (a far surface wrapped past the
 *    non-ambiguity range reads near zero) or beyond 16 bits of mm;
 *  - amplitude as the camera reports it (bit 15 kept: the registration masks
 *    on it);
 *  - confidence from the confidence map, 0 where the depth is 0.
 *
 * The camera model comes from the camera itself: at create one frame is
 * grabbed and the OpenCV model fitted to its per-pixel rays (as the importer
 * of recordings does); if that fails (nothing in view), [camera]'s keys are
 * the fallback and cam_info.note says so.
 *
 * libmesasr reports every failure as a negative number and nothing more.
 * An acquire that fails after at least half the timeout is a timeout
 * (-EAGAIN, the camera may answer next time); one that fails at once means
 * the device is gone (an unplugged USB device fails every transfer
 * immediately): -ENODEV, and the handle is not used again. */
#include <dlfcn.h>
#include <errno.h>
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "camera/camera_private.h"
#include "tofmosaic/common/clock.h"
#include "tofmosaic/common/config_rows.h"
#include "tofmosaic/vision/vision.h"

/* --- what libMesaSR.h declares (only what is used) ----------------------- */

typedef struct sr_device *SRCAM;

enum { SR_IT_DISTANCE = 0, SR_IT_AMPLITUDE = 1, SR_IT_CONF_MAP = 8 };
enum { SR_DT_USHORT = 3 };
enum {
	SR_AM_COR_FIX_PTRN = 0x0001,
	SR_AM_MEDIAN = 0x0004,
	SR_AM_CONF_MAP = 0x0100,
	SR_AM_DENOISE_ANF = 0x0800,
};

/* ImgEntry: two enums (int-sized), the data, the size. */
struct sr_img_entry {
	int img_type;
	int data_type;
	void *data;
	unsigned short width, height;
};

/* enum ModulationFrq: the SDK's order, from 0. */
static const struct {
	double mhz;
	int code;
} sr_freqs[] = {
	{ 40, 0 }, { 30, 1 }, { 21, 2 }, { 20, 3 }, { 19, 4 }, { 60, 5 },
	{ 15, 6 }, { 10, 7 }, { 29, 8 }, { 31, 9 }, { 14.5, 10 }, { 15.5, 11 },
};

/* The entry points, resolved by name; a NULL here is a missing symbol. */
struct sr_api {
	int (*OpenUSB)(SRCAM *cam, unsigned int serial);
	int (*OpenETH)(SRCAM *cam, const char *addr);
	int (*Close)(SRCAM cam);
	int (*SetMode)(SRCAM cam, int mode);
	int (*Acquire)(SRCAM cam);
	int (*GetImageList)(SRCAM cam, struct sr_img_entry **list);
	int (*CoordTrfFlt)(SRCAM cam, float *x, float *y, float *z, int px, int py, int pz);
	void (*SetTimeout)(SRCAM cam, int ms);
	int (*SetIntegrationTime)(SRCAM cam, unsigned char t);
	int (*SetAutoExposure)(SRCAM cam, unsigned char min, unsigned char max, unsigned char pct,
			       unsigned char desired);
	int (*SetAmplitudeThreshold)(SRCAM cam, unsigned short val);
	int (*SetModulationFrequency)(SRCAM cam, int freq);
	unsigned int (*ReadSerial)(SRCAM cam);
	int (*GetDeviceString)(SRCAM cam, char *buf, int len);
	unsigned int (*GetRows)(SRCAM cam);
	unsigned int (*GetCols)(SRCAM cam);
};

#define SR_SYM(name) { "SR_" #name, offsetof(struct sr_api, name) }
static const struct {
	const char *name;
	size_t offset;
} sr_syms[] = {
	SR_SYM(OpenUSB), SR_SYM(OpenETH), SR_SYM(Close), SR_SYM(SetMode), SR_SYM(Acquire),
	SR_SYM(GetImageList), SR_SYM(CoordTrfFlt), SR_SYM(SetTimeout), SR_SYM(SetIntegrationTime),
	SR_SYM(SetAutoExposure), SR_SYM(SetAmplitudeThreshold), SR_SYM(SetModulationFrequency),
	SR_SYM(ReadSerial), SR_SYM(GetDeviceString), SR_SYM(GetRows), SR_SYM(GetCols),
};

struct cam_sr4k {
	struct cam base;
	void *dl;
	struct sr_api api;
	SRCAM sr;
	bool gone;            /* the handle failed at once: never used again */
	int64_t timeout_us;
	float *x, *y, *z;     /* SR_CoordTrfFlt's output, one frame */
};

/* --- the conversion, separate from the library so that it can be tested
 * and fuzzed on any images -------------------------------------------- */

struct sr4k_images {
	const uint16_t *distance, *amplitude, *confidence; /* confidence may be NULL */
	const float *z;       /* [m] */
};

/* Fills out's images (w x h) from one acquisition; returns the pixels
 * with depth. */
static int sr4k_convert(const struct sr4k_images *in, int w, int h, struct tm_frame *out)
{
	size_t n = (size_t)w * (size_t)h;
	int valid = 0;
	for (size_t i = 0; i < n; i++) {
		uint16_t a = in->amplitude[i];
		double zm = in->z[i];
		bool ok = !(a & TM_AMP_SATURATED) && in->distance[i] != 0 && isfinite(zm) &&
			  zm >= TM_MIN_DEPTH_M && zm * 1000.0 < 65535.5;
		out->amplitude[i] = a;
		out->depth[i] = ok ? (uint16_t)lround(zm * 1000.0) : 0;
		if (out->depth[i] == 0)
			ok = false;
		if (out->confidence)
			out->confidence[i] = !ok ? 0 : in->confidence ? in->confidence[i] : 0xffff;
		valid += ok;
	}
	return valid;
}

/* Finds the 16-bit image of type t and size w x h in the list, or NULL. */
static const uint16_t *sr4k_image(const struct sr_img_entry *list, int n, int t, int w, int h)
{
	for (int i = 0; i < n; i++)
		if (list[i].img_type == t && list[i].data_type == SR_DT_USHORT && list[i].width == w &&
		    list[i].height == h && list[i].data)
			return list[i].data;
	return NULL;
}

/* One acquisition into out (and cs->x, y, z). */
static int sr4k_acquire(struct cam_sr4k *cs, struct tm_frame *out)
{
	const int w = cs->base.info.intr.width, h = cs->base.info.intr.height;
	if (cs->gone)
		return -ENODEV;
	int64_t t0 = clock_mono_us();
	int rc = cs->api.Acquire(cs->sr);
	int64_t utime = clock_utime();
	if (rc < 0) {
		if (clock_mono_us() - t0 >= cs->timeout_us / 2)
			return -EAGAIN;
		cs->gone = true;
		return -ENODEV;
	}
	struct sr_img_entry *list = NULL;
	int n = cs->api.GetImageList(cs->sr, &list);
	if (n <= 0 || !list)
		return -EIO;
	struct sr4k_images im = {
		.distance = sr4k_image(list, n, SR_IT_DISTANCE, w, h),
		.amplitude = sr4k_image(list, n, SR_IT_AMPLITUDE, w, h),
		.confidence = sr4k_image(list, n, SR_IT_CONF_MAP, w, h),
		.z = cs->z,
	};
	if (!im.distance || !im.amplitude)
		return -EPROTO;
	if (cs->api.CoordTrfFlt(cs->sr, cs->x, cs->y, cs->z, sizeof(float), sizeof(float), sizeof(float)) < 0)
		return -EIO;
	(void)sr4k_convert(&im, w, h, out);
	out->utime = utime;
	out->has_truth = false;
	return 0;
}

static int sr4k_grab(struct cam *c, struct tm_frame *out)
{
	return sr4k_acquire(container_of(c, struct cam_sr4k, base), out);
}

static void sr4k_destroy(struct cam *c)
{
	struct cam_sr4k *cs = container_of(c, struct cam_sr4k, base);
	/* a gone camera is still closed: the library frees its handle */
	if (cs->sr)
		(void)cs->api.Close(cs->sr);
	if (cs->dl)
		dlclose(cs->dl);
	free(cs->x);
	free(cs->y);
	free(cs->z);
	free(cs);
}

/* The rays of one frame, in OpenCV's axes (the camera's own x and y are
 * positive at column 0 and row 0), fitted to the lens model. */
static int sr4k_fit(struct cam_sr4k *cs, const struct tm_frame *f, struct tm_intrinsics *out, double *rms)
{
	size_t n = (size_t)f->width * (size_t)f->height;
	float *x = malloc(n * sizeof(float)), *y = malloc(n * sizeof(float)), *z = malloc(n * sizeof(float));
	int rc = -ENOMEM;
	if (x && y && z) {
		for (size_t i = 0; i < n; i++) {
			x[i] = -cs->x[i];
			y[i] = -cs->y[i];
			z[i] = f->depth[i] ? cs->z[i] : NAN;
		}
		rc = vis_fit_intrinsics(x, y, z, f->width, f->height, out, rms);
	}
	free(x);
	free(y);
	free(z);
	return rc;
}

static unsigned sr4k_mode(const struct tm_config *cfg)
{
	unsigned mode = SR_AM_CONF_MAP;
	if (cfg->sr4k.fix_pattern)
		mode |= SR_AM_COR_FIX_PTRN;
	if (cfg->sr4k.denoise_anf)
		mode |= SR_AM_DENOISE_ANF;
	if (cfg->sr4k.median)
		mode |= SR_AM_MEDIAN;
	return mode;
}

static struct cam *sr4k_create(const struct tm_config *cfg, struct sim_rig *rig, char *err, size_t errlen)
{
	const char *lib = cfg->sr4k.library;
	struct tm_frame *probe = NULL;
	int freq = -1, rc, e = EIO;
	for (size_t i = 0; i < sizeof(sr_freqs) / sizeof(sr_freqs[0]); i++)
		if (fabs(sr_freqs[i].mhz - cfg->camera.modulation_mhz) < 1e-6)
			freq = sr_freqs[i].code;
	if (freq < 0) {
		snprintf(err, errlen, "camera sr4k: libmesasr has no %g MHz modulation "
			 "(10, 14.5, 15, 15.5, 19, 20, 21, 29, 30, 31, 40 or 60)", cfg->camera.modulation_mhz);
		errno = EINVAL;
		return NULL;
	}
	if (cfg->sr4k.interface == CFG_SR4K_ETH && !cfg->sr4k.address[0]) {
		snprintf(err, errlen, "camera sr4k: [sr4k] interface = eth needs [sr4k] address");
		errno = EINVAL;
		return NULL;
	}
	if (cfg->sr4k.auto_exposure && cfg->sr4k.ae_min >= cfg->sr4k.ae_max) {
		snprintf(err, errlen, "camera sr4k: [sr4k] ae_min (%d) must be below ae_max (%d)",
			 cfg->sr4k.ae_min, cfg->sr4k.ae_max);
		errno = EINVAL;
		return NULL;
	}

	struct cam_sr4k *cs = calloc(1, sizeof(*cs));
	if (!cs)
		goto nomem;
	dlerror();
	cs->dl = dlopen(lib, RTLD_NOW | RTLD_LOCAL);
	if (!cs->dl) {
		const char *why = dlerror();
		snprintf(err, errlen, "camera sr4k: cannot load MESA's library %s: %s", lib, why ? why : "not found");
		e = ELIBACC;   /* a library that cannot be accessed */
		goto fail;
	}
	for (size_t i = 0; i < sizeof(sr_syms) / sizeof(sr_syms[0]); i++) {
		void *sym = dlsym(cs->dl, sr_syms[i].name);
		if (!sym) {
			snprintf(err, errlen, "camera sr4k: %s has no symbol %s (not MESA's libmesasr, or too old)",
				 lib, sr_syms[i].name);
			e = ELIBBAD;   /* a library, but not the one we need */
			goto fail;
		}
		/* POSIX: a function pointer and void * have the same representation */
		memcpy((char *)&cs->api + sr_syms[i].offset, &sym, sizeof(sym));
	}

	unsigned long serial = cfg_number(cfg->sr4k.serial);
	if (cfg->sr4k.interface == CFG_SR4K_ETH) {
		rc = cs->api.OpenETH(&cs->sr, cfg->sr4k.address);
		snprintf(cs->base.info.device, sizeof(cs->base.info.device), "eth:%s", cfg->sr4k.address);
	} else {
		rc = cs->api.OpenUSB(&cs->sr, (unsigned)serial);
		snprintf(cs->base.info.device, sizeof(cs->base.info.device), "usb:%s",
			 serial ? cfg->sr4k.serial : "first");
	}
	if (rc <= 0 || !cs->sr) {
		cs->sr = NULL;
		snprintf(err, errlen, "camera sr4k: no camera at %s (SR_Open%s returned %d)", cs->base.info.device,
			 cfg->sr4k.interface == CFG_SR4K_ETH ? "ETH" : "USB", rc);
		e = ENODEV;
		goto fail;
	}
	cs->api.SetTimeout(cs->sr, cfg->sr4k.timeout_ms);
	cs->timeout_us = (int64_t)cfg->sr4k.timeout_ms * 1000;
	int w = (int)cs->api.GetCols(cs->sr), h = (int)cs->api.GetRows(cs->sr);
	if (w != TM_SR4K_WIDTH || h != TM_SR4K_HEIGHT) {
		snprintf(err, errlen, "camera sr4k: %s delivers %dx%d images, not an SR4000's %dx%d",
			 cs->base.info.device, w, h, TM_SR4K_WIDTH, TM_SR4K_HEIGHT);
		e = ENOTSUP;
		goto fail;
	}
	const char *what = NULL;
	if (cs->api.SetMode(cs->sr, (int)sr4k_mode(cfg)) < 0)
		what = "SR_SetMode";
	else if (cs->api.SetModulationFrequency(cs->sr, freq) < 0)
		what = "SR_SetModulationFrequency";
	else if (cs->api.SetAmplitudeThreshold(cs->sr, (unsigned short)cfg->sr4k.amplitude_threshold) < 0)
		what = "SR_SetAmplitudeThreshold";
	else if (cfg->sr4k.auto_exposure
			 ? cs->api.SetAutoExposure(cs->sr, (unsigned char)cfg->sr4k.ae_min,
						   (unsigned char)cfg->sr4k.ae_max,
						   (unsigned char)cfg->sr4k.ae_percent,
						   (unsigned char)cfg->sr4k.ae_desired) < 0
			 : (cs->api.SetAutoExposure(cs->sr, 0xff, 0, 0, 0) < 0 ||
			    cs->api.SetIntegrationTime(cs->sr, (unsigned char)cfg->sr4k.integration_time) < 0))
		what = cfg->sr4k.auto_exposure ? "SR_SetAutoExposure" : "SR_SetIntegrationTime";
	if (what) {
		snprintf(err, errlen, "camera sr4k: %s: %s refused the setting", cs->base.info.device, what);
		e = EIO;
		goto fail;
	}

	struct cam_info *info = &cs->base.info;
	snprintf(info->model, sizeof(info->model), "SR4000");
	snprintf(info->serial, sizeof(info->serial), "0x%08x", cs->api.ReadSerial(cs->sr));
	char devstr[256] = "";
	if (cs->api.GetDeviceString(cs->sr, devstr, (int)sizeof(devstr)) >= 0) {
		devstr[sizeof(devstr) - 1] = '\0';
		size_t used = strlen(info->device);
		snprintf(info->device + used, sizeof(info->device) - used, " %s", devstr);
	}
	/* at 30 MHz with the default exposure the camera gives about 54 fps */
	info->frame_period_s = 1.0 / 54.0;
	size_t npx = (size_t)w * (size_t)h;
	cs->x = malloc(npx * sizeof(float));
	cs->y = malloc(npx * sizeof(float));
	cs->z = malloc(npx * sizeof(float));
	probe = tm_frame_new(w, h, true);
	if (!cs->x || !cs->y || !cs->z || !probe)
		goto nomem;
	info->intr = (struct tm_intrinsics){ .width = w, .height = h };

	/* the lens from the camera's own rays */
	rc = sr4k_acquire(cs, probe);
	if (rc < 0) {
		snprintf(err, errlen, "camera sr4k: %s: first frame: %s", info->device, strerror(-rc));
		e = -rc;
		goto fail;
	}
	double rms = 0;
	if (sr4k_fit(cs, probe, &info->intr, &rms) == 0) {
		snprintf(info->note, sizeof(info->note), "lens fitted to the camera's rays (%.2f px RMS)", rms);
	} else {
		info->intr = (struct tm_intrinsics){ .width = w, .height = h, .fx = cfg->camera.fx,
						     .fy = cfg->camera.fy, .cx = cfg->camera.cx, .cy = cfg->camera.cy,
						     .dist = { cfg->camera.k1, cfg->camera.k2, cfg->camera.p1,
							       cfg->camera.p2, cfg->camera.k3 } };
		snprintf(info->note, sizeof(info->note),
			 "too little in view to fit the lens: [camera]'s model is used");
	}
	tm_frame_free(probe);
	(void)rig;
	return &cs->base;

nomem:
	snprintf(err, errlen, "camera sr4k: out of memory");
	e = ENOMEM;
fail:
	tm_frame_free(probe);
	if (cs)
		sr4k_destroy(&cs->base);
	errno = e;
	return NULL;
}

static bool sr4k_on_usb(const struct tm_config *cfg)
{
	return cfg->sr4k.interface == CFG_SR4K_USB;
}

/* selftest's fix lines for the SR4000 (src/cli/selftest.c gives the rest) */
static const char *sr4k_fix(const struct tm_config *cfg, int err)
{
	switch (err) {
	case EACCES:
	case EPERM:
		return "no permission on the camera's USB device: install the udev rule "
		       "70-tofmosaic.rules (the package and make install put it in lib/udev/rules.d), "
		       "then udevadm trigger, and run as a user in group tofmosaic (the daemon's user is)";
	case ENOENT:
	case ENODEV:
	case ENXIO:
		return "no camera found: check the USB or Ethernet cable and the power supply, and "
		       "[sr4k] serial / address in the config";
	case ELIBACC:
	case ELIBBAD:
		return "MESA's libmesasr is missing or incomplete: install the SDK (libmesasr-dev from "
		       "MESA) or set [sr4k] library to its path";
	case ETIMEDOUT:
	case EAGAIN:
		return "the camera did not deliver a frame in time: power-cycle it; check the USB cable "
		       "and that nothing else (a running tofmosaicd?) holds it";
	default:
		return NULL;
	}
}

/* [sr4k] and [usb]: the camera, and how its arrival on USB is watched. */
CFG_LABELS(interface_label, [CFG_SR4K_USB] = "usb", [CFG_SR4K_ETH] = "eth")
CFG_LABELS(presence_label, [CFG_USB_AUTO] = "auto", [CFG_USB_HOTPLUG] = "hotplug",
	   [CFG_USB_POLL] = "poll", [CFG_USB_OFF] = "off")

static const char *check_serial(const char *v)
{
	return cfg_check_number(v, 0xffffffffUL);
}

static const char *check_usb_id(const char *v)
{
	const char *why = cfg_check_number(v, 0xffff);
	if (!why && cfg_number(v) == 0)
		why = "must not be 0";
	return why;
}

static const struct cfg_key sr4k_keys[] = {
	/* [sr4k]: the real camera through MESA's libmesasr (src/camera/sr4k.c) */
	K_STR(sr4k, library, "libmesasr.so", RESTART,
	      "MESA's libmesasr, opened at run time (a name the loader finds, or a path)", cfg_check_not_empty),
	K_ENUM(sr4k, interface, "usb", interface_label, RESTART, "How the camera is connected"),
	K_STR(sr4k, serial, "0", RESTART,
	      "USB: serial number of the camera to open (as on its label, e.g. 0x4000002f), 0 = the first",
	      check_serial),
	K_STR(sr4k, address, "", RESTART, "Ethernet: the camera's IPv4 address", NULL),
	K_INT(sr4k, timeout_ms, "1000", 50, 60000, RESTART,
	      "Bound of every exchange with the camera (SR_SetTimeout) [ms]"),
	K_INT(sr4k, integration_time, "30", 0, 255, RESTART,
	      "Integration time code N: 0.3 ms + N x 0.1 ms (unused with auto_exposure)"),
	K_BOOL(sr4k, auto_exposure, "false", RESTART, "Let the camera choose the integration time"),
	K_INT(sr4k, ae_min, "1", 0, 254, RESTART, "Auto-exposure: shortest integration time code"),
	K_INT(sr4k, ae_max, "150", 1, 255, RESTART, "Auto-exposure: longest integration time code"),
	K_INT(sr4k, ae_percent, "5", 0, 100, RESTART,
	      "Auto-exposure: percentage of pixels above the histogram position it steers [%]"),
	K_INT(sr4k, ae_desired, "70", 0, 255, RESTART, "Auto-exposure: where that position should sit [0..255]"),
	K_INT(sr4k, amplitude_threshold, "0", 0, 32767, RESTART,
	      "Pixels of lower amplitude read distance 0 (no data) [counts]"),
	K_BOOL(sr4k, fix_pattern, "true", RESTART, "Fixed-pattern noise correction (AM_COR_FIX_PTRN)"),
	K_BOOL(sr4k, denoise_anf, "false", RESTART, "The camera's 5x5 adaptive neighbourhood filter (AM_DENOISE_ANF)"),
	K_BOOL(sr4k, median, "false", RESTART, "The camera's 3x3 median filter (AM_MEDIAN)"),
	K_DBL(sr4k, reopen_s, "2", 0.1, 3600, RESTART,
	      "While there is no camera, try to open it this often [s]"),

	/* [usb]: the camera's arrival and departure on the bus (src/camera/usb_presence.c) */
	K_ENUM(usb, presence, "auto", presence_label, RESTART,
	       "Watch the camera on USB: hotplug, poll, auto (hotplug where libusb has it), off"),
	K_STR(usb, vendor, "0x1ad2", RESTART, "USB vendor id of the camera (MESA Imaging)", check_usb_id),
	K_STR(usb, product, "0x0075", RESTART, "USB product id of the camera (SR4000)", check_usb_id),
	K_DBL(usb, poll_s, "1", 0.1, 60, RESTART, "Period of the bus scan when polling [s]"),
	{ 0 }
};

const struct cam_ops cam_sr4k_ops = {
	.keys = sr4k_keys,
	.name = "sr4k",
	.caps = CAM_CAP_MAY_LEAVE,
	.create = sr4k_create,
	.grab = sr4k_grab,
	.destroy = sr4k_destroy,
	.on_usb = sr4k_on_usb,
	.fix = sr4k_fix,
};

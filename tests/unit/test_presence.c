/* test_presence.c - the camera's comings and goings.
 *
 *  - presence_decide(), every case;
 *  - the real libusb path as far as a machine without the camera allows:
 *    the watch initialises, registers (hot-plug or polling), hands its fds
 *    over and takes them back, and reports the SR4000 absent;
 *  - the keeper in the daemon's sd-event loop with the real scan
 *    controller, the simulated turntable and the SR4000 backend on the
 *    libmesasr stand-in, driven through its seam (presence_event): a USB
 *    departure in the middle of a scan aborts it (table stopped, scan.json
 *    incomplete, the frames before kept), the controller says "no camera"
 *    and refuses a scan, a retry while the bus is not watched reopens the
 *    camera, and the next scan is complete. */
#include <dirent.h>
#include <fcntl.h>
#include <pthread.h>
#include <poll.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>
#include <cmocka.h>

#include "tm_test.h"

#include "daemon/presence.h"
#include "daemon/scan.h"
#include "helpers/scan_rig.h"
#include "helpers/tmpdir.h"
#include "tofmosaic/camera/camera.h"
#include "tofmosaic/common/log.h"
#include "tofmosaic/common/sim_rig.h"
#include "tofmosaic/config/config.h"
#include "tofmosaic/store/store.h"
#include "tofmosaic/turntable/turntable.h"
#include "tofmosaic/camera/usb_presence.h"

/* What another library writes to stderr inside a catch comes back to the
 * caller and not to stderr; a log line of another thread waits for the
 * catch to end rather than landing in it. */
static void *log_from_thread(void *ud)
{
	(void)ud;
	log_info("test_presence: a line from another thread");
	return NULL;
}

static void test_log_catch(void **state)
{
	(void)state;
	struct log_catch lc;
	char buf[256];
	assert_int_equal(log_catch_begin(&lc), 0);
	pthread_t th;
	assert_int_equal(pthread_create(&th, NULL, log_from_thread, NULL), 0);
	usleep(50000);   /* the thread is now waiting for the catch */
	fprintf(stderr, "vendor: line one\n");
	assert_int_equal(write(STDERR_FILENO, "vendor: line two\n", 17), 17);
	size_t n = log_catch_end(&lc, buf, sizeof(buf));
	pthread_join(th, NULL);
	assert_string_equal(buf, "vendor: line one\nvendor: line two\n");
	assert_int_equal(n, strlen(buf));
	/* a small buffer: cut, terminated */
	assert_int_equal(log_catch_begin(&lc), 0);
	fprintf(stderr, "0123456789");
	assert_int_equal(log_catch_end(&lc, buf, 5), 4);
	assert_string_equal(buf, "0123");
	/* stderr is itself again */
	assert_int_equal(fcntl(STDERR_FILENO, F_GETFD), 0);
}

static void test_decide(void **state)
{
	const enum presence_action N = PRESENCE_NOTHING, O = PRESENCE_OPEN, C = PRESENCE_CLOSE;
	/* [have_cam][watch][present] */
	static const struct {
		enum presence_event ev;
		enum presence_action want[2][2][2];
	} table[] = {
		{ PRESENCE_USB_ARRIVED, { { { O, O }, { O, O } }, { { N, N }, { N, N } } } },
		{ PRESENCE_USB_LEFT, { { { N, N }, { N, N } }, { { C, C }, { C, C } } } },
		{ PRESENCE_LOST, { { { N, N }, { N, N } }, { { C, C }, { C, C } } } },
		/* without a camera a retry opens, unless the watched bus says it is not there */
		{ PRESENCE_RETRY, { { { O, O }, { N, O } }, { { N, N }, { N, N } } } },
	};
	for (size_t t = 0; t < sizeof(table) / sizeof(table[0]); t++)
		for (int have = 0; have < 2; have++)
			for (int watch = 0; watch < 2; watch++)
				for (int there = 0; there < 2; there++)
					if (presence_decide(have, watch, there, table[t].ev) != table[t].want[have][watch][there])
						fail_msg("event %d, have %d, watch %d, present %d: %d", (int)table[t].ev, have,
							 watch, there, (int)presence_decide(have, watch, there, table[t].ev));
}

/* --- libusb --------------------------------------------------------------- */

struct fds_seen {
	int added, removed, open;
	int events;
};

static void count_fds(int fd, short events, bool added, void *ud)
{
	struct fds_seen *s = ud;
	assert_true(fd >= 0);
	if (added) {
		s->added++;
		s->open++;
		assert_true(events & POLLIN);
	} else {
		s->removed++;
		s->open--;
	}
}

static void count_events(bool present, void *ud)
{
	((struct fds_seen *)ud)->events++;
}

static void test_usb_watch(void **state)
{
	char err[512];
	const enum cfg_usb_presence modes[] = { CFG_USB_AUTO, CFG_USB_POLL, CFG_USB_HOTPLUG };
	const char *const names[] = { "auto", "poll", "hotplug" };
	for (size_t m = 0; m < 3; m++) {
		struct fds_seen seen = { 0 };
		struct usbp *p = usbp_new(0x1ad2, 0x0075, modes[m], count_events, count_fds, &seen, err, sizeof(err));
		if (!p && m == 2 && strstr(err, "no hot-plug support")) {
			print_message("this libusb has no hot-plug: %s\n", err);
			continue;
		}
		if (!p)
			fail_msg("[usb] presence = %s: %s", names[m], err);
		print_message("[usb] presence = %s: %s, %d fds\n", names[m],
			      usbp_uses_hotplug(p) ? "hot-plug" : "polling", seen.added);
		assert_int_equal(usbp_uses_hotplug(p), m != 1);
		/* no SR4000 on this machine (a test box has none) */
		assert_false(usbp_present(p));
		assert_int_equal(usbp_count(p), 0);
		if (usbp_uses_hotplug(p)) {
			/* libusb's event fd (and its timerfd) for the loop to watch */
			assert_true(seen.added >= 1);
			assert_int_equal(usbp_handle_events(p), 0);
		} else {
			assert_int_equal(seen.added, 0);
		}
		assert_int_equal(usbp_poll(p), 0);
		assert_false(usbp_present(p));
		assert_int_equal(seen.events, 0);
		usbp_free(p);
		/* every fd handed over is taken back before libusb closes it */
		assert_int_equal(seen.open, 0);
	}
	/* a device that is surely absent too, by polling */
	struct fds_seen seen = { 0 };
	struct usbp *p = usbp_new(0xfffe, 0xfffe, CFG_USB_POLL, count_events, count_fds, &seen, err, sizeof(err));
	assert_non_null(p);
	assert_false(usbp_present(p));
	usbp_free(p);
}

/* --- the keeper with the scan controller ------------------------------------- */

struct rig {
	struct scan_rig s;
	struct presence *pr;
};

/* Runs the loop until cond or 20 s. */
static void run_until(struct rig *r, bool (*cond)(struct rig *))
{
	for (int i = 0; i < 20000 && !cond(r); i++)
		assert_true(sd_event_run(r->s.ev, 1000) >= 0);
	assert_true(cond(r));
}

/* The scan under way is the one directory under the store root. */
static bool two_frames(struct rig *r)
{
	if (!r->s.dir[0]) {
		DIR *d = opendir(r->s.cfg.store.root);
		struct dirent *e;
		while (d && (e = readdir(d)))
			if (e->d_name[0] != '.')
				snprintf(r->s.dir, sizeof(r->s.dir), "%s/%s", r->s.cfg.store.root, e->d_name);
		if (d)
			closedir(d);
	}
	char path[1100];
	snprintf(path, sizeof(path), "%s/frames/0001_confidence.png", r->s.dir);
	return r->s.dir[0] && access(path, F_OK) == 0;
}

static bool scan_done(struct rig *r)
{
	return r->s.done > 0;
}

static void make_plane_bdat(const char *path)
{
	/* a recording of a wall 2 m away is all this test needs */
	size_t n = (size_t)TM_SR4K_WIDTH * TM_SR4K_HEIGHT;
	float *zxy = calloc(3 * n, sizeof(float));
	uint16_t *ac = calloc(2 * n, sizeof(uint16_t));
	for (size_t i = 0; i < n; i++) {
		int u = (int)(i % TM_SR4K_WIDTH), v = (int)(i / TM_SR4K_WIDTH);
		zxy[i] = 2.0f;
		zxy[n + i] = -2.0f * (float)(u - 88) / 250.0f;
		zxy[2 * n + i] = -2.0f * (float)(v - 72) / 250.0f;
		ac[i] = 2000;
		ac[n + i] = 60000;
	}
	FILE *f = fopen(path, "wb");
	assert_non_null(f);
	assert_int_equal(fwrite(zxy, sizeof(float), 3 * n, f), 3 * n);
	assert_int_equal(fwrite(ac, sizeof(uint16_t), 2 * n, f), 2 * n);
	fclose(f);
	free(zxy);
	free(ac);
}

static void test_keeper(void **state)
{
	const char *dir = *state;
	char err[512], self[200];
	ssize_t len = readlink("/proc/self/exe", self, sizeof(self) - 1);
	assert_true(len > 0);
	self[len] = '\0';
	*strrchr(self, '/') = '\0';
	make_plane_bdat(tmpdir_pathf("%s/wall.bdat", dir));
	setenv("MESASR_STANDIN_DATA", tmpdir_pathf("%s/wall.bdat", dir), 1);

	struct rig *r = calloc(1, sizeof(*r));
	assert_non_null(r);
	scan_rig_init(&r->s, tmpdir_pathf("%.200s/scans", dir));
	assert_int_equal(cfg_set(&r->s.cfg, "camera", "backend", "sr4k", NULL, 0), 0);
	snprintf(r->s.cfg.sr4k.library, sizeof(r->s.cfg.sr4k.library), "%.200s/libmesasr.so", self);
	assert_int_equal(cfg_set(&r->s.cfg, "usb", "presence", "off", NULL, 0), 0);
	r->s.cfg.scan.stops = 4;
	r->s.cfg.scan.settle_ms = 0;
	r->s.cfg.sim_turntable.time_scale = 200;
	bool absent = true;
	r->pr = presence_new(r->s.ev, &r->s.cfg, r->s.sim, true, err, sizeof(err), &absent);
	if (!r->pr)
		fail_msg("%s", err);
	assert_false(absent);
	struct scan_parts parts = { .cam = presence_camera(r->pr), .camera_lost = presence_lost_cb,
				    .camera_lost_ud = r->pr };
	scan_rig_up(&r->s, false, &parts);
	presence_attach(r->pr, r->s.scan);
	assert_int_equal(scanctl_state(r->s.scan), SCAN_IDLE);

	/* a scan under way when the camera leaves the bus */
	assert_int_equal(scanctl_start(r->s.scan, NULL, err, sizeof(err)), 0);
	struct scan *s = NULL;
	run_until(r, two_frames);
	presence_event(r->pr, PRESENCE_USB_LEFT);
	assert_null(presence_camera(r->pr));
	assert_int_equal(r->s.done, 1);
	assert_int_equal(r->s.complete, 0);
	assert_int_equal(scanctl_state(r->s.scan), SCAN_NO_CAMERA);
	struct tt_status st;
	assert_int_equal(tt_poll(r->s.tt, &st), 0);
	assert_true(st.state != TT_MOVING && st.state != TT_HOMING);
	s = scan_open(r->s.dir, err, sizeof(err));
	if (!s)
		fail_msg("%s", err);
	assert_false(s->complete);
	assert_true(s->nframes >= 2);
	scan_close(s);
	/* nothing to scan with */
	assert_int_equal(scanctl_start(r->s.scan, NULL, err, sizeof(err)), -ENODEV);
	assert_non_null(strstr(err, "no camera: unplugged"));
	/* a second departure changes nothing */
	presence_event(r->pr, PRESENCE_USB_LEFT);
	assert_null(presence_camera(r->pr));

	/* back: the bus is not watched here, so the retry reopens it */
	presence_event(r->pr, PRESENCE_RETRY);
	assert_non_null(presence_camera(r->pr));
	assert_int_not_equal(scanctl_state(r->s.scan), SCAN_NO_CAMERA);
	presence_event(r->pr, PRESENCE_USB_ARRIVED);   /* already open: nothing */
	struct cam *same = presence_camera(r->pr);
	assert_non_null(same);
	r->s.done = 0;
	assert_int_equal(scanctl_start(r->s.scan, NULL, err, sizeof(err)), 0);
	run_until(r, scan_done);
	assert_int_equal(r->s.complete, 1);
	s = scan_open(r->s.dir, err, sizeof(err));
	assert_non_null(s);
	assert_true(s->complete);
	assert_int_equal(s->nframes, 4);
	scan_close(s);

	/* the controller first: it holds the keeper's camera */
	scanctl_free(r->s.scan);
	r->s.scan = NULL;
	presence_free(r->pr);
	scan_rig_down(&r->s);
	free(r);
	unsetenv("MESASR_STANDIN_DATA");
}

int main(void)
{
	const struct CMUnitTest tests[] = {
		cmocka_unit_test(test_log_catch),
		cmocka_unit_test(test_decide),
		cmocka_unit_test(test_usb_watch),
		cmocka_unit_test_setup_teardown(test_keeper, tmpdir_setup, tmpdir_teardown),
	};
	return cmocka_run_group_tests(tests, NULL, NULL);
}

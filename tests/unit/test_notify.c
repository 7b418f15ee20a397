/* test_notify.c - what the daemon tells systemd, in-process: a datagram
 * socket of the test's own as NOTIFY_SOCKET, the real scan controller with
 * the simulated camera and turntable in an sd-event loop.
 *
 *  - the freshness bound for a watchdog period (half, never under 2 s);
 *  - no camera: STATUS= says what start-up waits for, no READY=1; the
 *    camera arrives: READY=1 with STATUS=idle; it leaves: STATUS= says so
 *    and READY=1 is not repeated;
 *  - without a camera for good: READY=1 once the wait is over;
 *  - WATCHDOG=1 from the timer; RELOADING=1 with MONOTONIC_USEC= and
 *    READY=1 around a reload; STOPPING=1.
 * (tests/system/sd_notify.sh does the same against the daemon process, with
 * a scan and a stalled worker.) */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <sys/un.h>
#include <time.h>
#include <unistd.h>
#include <cmocka.h>

#include "tm_test.h"

#include "daemon/notify.h"
#include "daemon/scan.h"
#include "helpers/scan_rig.h"
#include "helpers/tmpdir.h"
#include "tofmosaic/camera/camera.h"
#include "tofmosaic/common/config.h"
#include "tofmosaic/common/sim_rig.h"
#include "tofmosaic/turntable/turntable.h"

static void test_max_age(void **state)
{
	assert_int_equal(notify_max_age_us(0), 2000000);
	assert_int_equal(notify_max_age_us(2000000), 2000000);
	assert_int_equal(notify_max_age_us(20000000), 10000000);
}

struct rig {
	struct scan_rig s;
	int sock;
	char msg[1024];
};

static void rig_up(struct rig *r, const char *dir)
{
	scan_rig_init(&r->s, tmpdir_pathf("%.200s/scans", dir));
	/* no camera yet, as the keeper starts when the SR4000 is not there */
	struct scan_parts parts = { .cam = NULL, .register_frames = true };
	scan_rig_up(&r->s, true, &parts);

	struct sockaddr_un sa = { .sun_family = AF_UNIX };
	snprintf(sa.sun_path, sizeof(sa.sun_path), "%.80s/notify", dir);
	r->sock = socket(AF_UNIX, SOCK_DGRAM | SOCK_CLOEXEC | SOCK_NONBLOCK, 0);
	assert_true(r->sock >= 0);
	assert_int_equal(bind(r->sock, (struct sockaddr *)&sa, sizeof(sa)), 0);
	setenv("NOTIFY_SOCKET", sa.sun_path, 1);
	/* a tick every 0.1 s */
	setenv("WATCHDOG_USEC", "400000", 1);
	unsetenv("WATCHDOG_PID");
}

static void rig_down(struct rig *r)
{
	scan_rig_down(&r->s);
	close(r->sock);
	unsetenv("NOTIFY_SOCKET");
	unsetenv("WATCHDOG_USEC");
}

/* The next datagram that is not a bare WATCHDOG=1, running the loop up to
 * ms for it; NULL if none came. watchdogs counts the bare ones. */
static const char *next_msg(struct rig *r, int ms, int *watchdogs)
{
	for (int i = 0; i <= ms; i++) {
		ssize_t n;
		while ((n = recv(r->sock, r->msg, sizeof(r->msg) - 1, 0)) >= 0) {
			r->msg[n] = '\0';
			if (strcmp(r->msg, "WATCHDOG=1") != 0)
				return r->msg;
			if (watchdogs)
				(*watchdogs)++;
		}
		assert_true(sd_event_run(r->s.ev, 1000) >= 0);
	}
	return NULL;
}

static void test_ready_when_the_camera_comes(void **state)
{
	struct rig r = { 0 };
	char err[512];
	rig_up(&r, *state);
	struct notify *n = notify_new(r.s.ev, r.s.scan, 30, err, sizeof(err));
	if (!n)
		fail_msg("%s", err);
	const char *m = next_msg(&r, 100, NULL);
	assert_non_null(m);
	assert_string_equal(m, "STATUS=starting: waiting for the camera (no camera yet)");
	int wd = 0;
	assert_null(next_msg(&r, 300, &wd));   /* nothing new, READY=1 least of all */
	assert_true(wd >= 2);

	scanctl_set_camera(r.s.scan, r.s.cam, NULL);
	m = next_msg(&r, 100, NULL);
	assert_non_null(m);
	assert_string_equal(m, "READY=1\nSTATUS=idle");
	scanctl_publish_status(r.s.scan);        /* unchanged: not sent again */
	assert_null(next_msg(&r, 50, NULL));

	scanctl_set_camera(r.s.scan, NULL, "unplugged: it left the USB bus");
	m = next_msg(&r, 100, NULL);
	assert_non_null(m);
	assert_string_equal(m, "STATUS=no camera: unplugged: it left the USB bus");
	scanctl_set_camera(r.s.scan, r.s.cam, NULL);
	m = next_msg(&r, 100, NULL);
	assert_non_null(m);
	assert_string_equal(m, "STATUS=idle");

	notify_reloading(n);
	m = next_msg(&r, 100, NULL);
	assert_non_null(m);
	const char *mono = strstr(m, "MONOTONIC_USEC=");
	assert_true(strncmp(m, "RELOADING=1\n", 12) == 0 && mono);
	struct timespec ts;
	clock_gettime(CLOCK_MONOTONIC, &ts);
	long long now = (long long)ts.tv_sec * 1000000 + ts.tv_nsec / 1000, then = atoll(mono + 15);
	assert_true(then <= now && now - then < 1000000);
	notify_reloaded(n);
	m = next_msg(&r, 100, NULL);
	assert_non_null(m);
	assert_string_equal(m, "READY=1\nSTATUS=idle");

	notify_stopping(n);
	m = next_msg(&r, 100, NULL);
	assert_non_null(m);
	assert_string_equal(m, "STOPPING=1\nSTATUS=stopping");
	scanctl_set_camera(r.s.scan, NULL, "gone");   /* after STOPPING=1: silence */
	assert_null(next_msg(&r, 50, NULL));
	notify_free(n);
	rig_down(&r);
}

static void test_ready_without_the_camera_after_the_wait(void **state)
{
	struct rig r = { 0 };
	char err[512];
	rig_up(&r, *state);
	struct notify *n = notify_new(r.s.ev, r.s.scan, 0.2, err, sizeof(err));
	assert_non_null(n);
	/* before READY=1 there is no reload to announce */
	notify_reloading(n);
	const char *m = next_msg(&r, 100, NULL);
	assert_non_null(m);
	assert_string_equal(m, "STATUS=starting: waiting for the camera (no camera yet)");
	m = next_msg(&r, 400, NULL);
	assert_non_null(m);
	assert_string_equal(m, "READY=1\nSTATUS=no camera: no camera yet");
	notify_free(n);
	rig_down(&r);
}

int main(void)
{
	const struct CMUnitTest tests[] = {
		cmocka_unit_test(test_max_age),
		cmocka_unit_test_setup_teardown(test_ready_when_the_camera_comes, tmpdir_setup, tmpdir_teardown),
		cmocka_unit_test_setup_teardown(test_ready_without_the_camera_after_the_wait, tmpdir_setup,
						tmpdir_teardown),
	};
	return cmocka_run_group_tests(tests, NULL, NULL);
}

/* test_turntable_modbus.c - the Modbus drive backend against an independent
 * peer: tests/modbus/drive_emulator.py (pymodbus), over loopback TCP on a
 * free port and over RTU on a socat pseudo-terminal pair, for every profile:
 * homing, a sequence of moves, stopping mid-move; alarms during a move and
 * their reset by homing; a silent drive, exception answers, corrupt frames,
 * a dropped link. The emulator's control channel injects the faults. */
#include <fcntl.h>
#include <math.h>
#include <setjmp.h>
#include <signal.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/un.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>
#include <cmocka.h>

#include "tm_test.h"

#include "tofmosaic/common/clock.h"
#include "tofmosaic/config/config.h"
#include "tofmosaic/turntable/turntable.h"
#include "turntable/modbus_private.h"

static char python[512];

struct peer {
	char dir[64];
	char ctl[96];
	char client_dev[96];  /* RTU: the pty end the backend opens */
	int port;              /* TCP */
	pid_t emu, socat;
	char profile[16];
	bool rtu;
};

static void sleep_ms(int ms)
{
	nanosleep(&(struct timespec){ ms / 1000, (long)(ms % 1000) * 1000000L }, NULL);
}

static bool exists(const char *p)
{
	struct stat s;
	return stat(p, &s) == 0;
}

/* Every child still running, so that a test that failed half-way (cmocka
 * jumps out of it) leaves no emulator behind. */
static pid_t children[8];

static void remember(pid_t pid)
{
	for (size_t i = 0; i < sizeof(children) / sizeof(children[0]); i++)
		if (!children[i]) {
			children[i] = pid;
			return;
		}
}

static void forget(pid_t pid)
{
	for (size_t i = 0; i < sizeof(children) / sizeof(children[0]); i++)
		if (children[i] == pid)
			children[i] = 0;
}

static int kill_children(void **state)
{
	for (size_t i = 0; i < sizeof(children) / sizeof(children[0]); i++)
		if (children[i] > 0) {
			kill(children[i], SIGTERM);
			waitpid(children[i], NULL, 0);
			children[i] = 0;
		}
	return 0;
}

static pid_t spawn(const char *const argv[])
{
	pid_t pid = fork();
	if (pid == 0) {
		int fd = open("/dev/null", O_RDONLY);
		if (fd >= 0)
			dup2(fd, 0);
		execvp(argv[0], (char *const *)argv);
		_exit(127);
	}
	if (pid > 0)
		remember(pid);
	return pid;
}

static void stop_pid(pid_t *pid)
{
	if (*pid > 0) {
		kill(*pid, SIGTERM);
		waitpid(*pid, NULL, 0);
		forget(*pid);
	}
	*pid = 0;
}

static const char *find_python(void)
{
	if (python[0])
		return python;
	FILE *p = popen("tests/modbus/pyenv", "r");
	assert_non_null(p);
	if (!fgets(python, sizeof(python), p))
		python[0] = '\0';
	assert_int_equal(pclose(p), 0);
	python[strcspn(python, "\n")] = '\0';
	assert_true(python[0] != '\0');
	return python;
}

/* Starts the emulator (and for RTU the pty pair); port 0 = any free one. */
static void start_emulator(struct peer *p, int port, const char *extra)
{
	char ready[160], portarg[16];
	const char *argv[24];
	int n = 0;
	snprintf(ready, sizeof(ready), "%s/ready", p->dir);
	unlink(ready);
	snprintf(portarg, sizeof(portarg), "%d", port);
	argv[n++] = find_python();
	argv[n++] = "tests/modbus/drive_emulator.py";
	argv[n++] = "--profile";
	argv[n++] = p->profile;
	char drive_dev[160];
	snprintf(drive_dev, sizeof(drive_dev), "%s/drive", p->dir);
	if (p->rtu) {
		argv[n++] = "--rtu";
		argv[n++] = drive_dev;
	} else {
		argv[n++] = "--tcp";
		argv[n++] = portarg;
	}
	argv[n++] = "--ctl";
	argv[n++] = p->ctl;
	argv[n++] = "--ready";
	argv[n++] = ready;
	argv[n++] = "--start-steps";
	argv[n++] = "3000";
	char extra_copy[128], *save = NULL;
	snprintf(extra_copy, sizeof(extra_copy), "%s", extra ? extra : "");
	for (char *w = strtok_r(extra_copy, " ", &save); w && n < 22; w = strtok_r(NULL, " ", &save))
		argv[n++] = w;
	argv[n] = NULL;
	p->emu = spawn(argv);
	assert_true(p->emu > 0);
	for (int i = 0; i < 300 && !exists(ready); i++)
		sleep_ms(50);
	assert_true(exists(ready));
	if (!p->rtu) {
		FILE *f = fopen(ready, "r");
		assert_non_null(f);
		assert_int_equal(fscanf(f, "%d", &p->port), 1);
		fclose(f);
	}
}

static void start_peer(struct peer *p, const char *profile, bool rtu, const char *extra)
{
	memset(p, 0, sizeof(*p));
	snprintf(p->dir, sizeof(p->dir), "/tmp/tm-modbus.XXXXXX");
	assert_non_null(mkdtemp(p->dir));
	snprintf(p->ctl, sizeof(p->ctl), "%s/ctl", p->dir);
	snprintf(p->profile, sizeof(p->profile), "%s", profile);
	p->rtu = rtu;
	if (rtu) {
		char a[160], b[160];
		snprintf(a, sizeof(a), "pty,raw,echo=0,link=%s/drive", p->dir);
		snprintf(b, sizeof(b), "pty,raw,echo=0,link=%s/client", p->dir);
		snprintf(p->client_dev, sizeof(p->client_dev), "%s/client", p->dir);
		const char *argv[] = { "socat", "-d", "-d", a, b, NULL };
		p->socat = spawn(argv);
		char drive[160];
		snprintf(drive, sizeof(drive), "%s/drive", p->dir);
		for (int i = 0; i < 100 && !(exists(drive) && exists(p->client_dev)); i++)
			sleep_ms(20);
		assert_true(exists(p->client_dev));
	}
	start_emulator(p, 0, extra);
}

static void stop_peer(struct peer *p)
{
	stop_pid(&p->emu);
	stop_pid(&p->socat);
	char cmd[128];
	snprintf(cmd, sizeof(cmd), "rm -rf '%s'", p->dir);
	assert_int_equal(system(cmd), 0);
}

/* One line to the emulator's control channel; its answer in out. */
static void ctl(struct peer *p, char *out, size_t n, const char *fmt, ...)
{
	char line[128];
	va_list ap;
	va_start(ap, fmt);
	vsnprintf(line, sizeof(line) - 1, fmt, ap);
	va_end(ap);
	strcat(line, "\n");
	int fd = socket(AF_UNIX, SOCK_STREAM, 0);
	struct sockaddr_un sa = { .sun_family = AF_UNIX };
	snprintf(sa.sun_path, sizeof(sa.sun_path), "%s", p->ctl);
	assert_int_equal(connect(fd, (struct sockaddr *)&sa, sizeof(sa)), 0);
	assert_int_equal(write(fd, line, strlen(line)), (ssize_t)strlen(line));
	shutdown(fd, SHUT_WR);
	size_t got = 0;
	ssize_t r;
	while (got + 1 < n && (r = read(fd, out + got, n - got - 1)) > 0)
		got += (size_t)r;
	out[got] = '\0';
	close(fd);
	assert_true(strncmp(out, "error", 5) != 0);
}

/* A number from the emulator's status JSON. */
static long emu_status(struct peer *p, const char *key)
{
	char js[1024], pat[64];
	ctl(p, js, sizeof(js), "status");
	snprintf(pat, sizeof(pat), "\"%s\": ", key);
	const char *at = strstr(js, pat);
	if (!at)
		fail_msg("no %s in %s", key, js);
	at += strlen(pat);
	if (strncmp(at, "true", 4) == 0)
		return 1;
	if (strncmp(at, "false", 5) == 0)
		return 0;
	return strtol(at, NULL, 10);
}

static struct tm_config cfg;

/* The emulated generic drive's map, as its description lists it, with
 * 32-bit values low word first. */
static void generic_map(struct tm_config *c)
{
	c->modbus.generic_status_reg = 0x100;
	c->modbus.generic_ready_bit = 0;
	c->modbus.generic_moving_bit = 1;
	c->modbus.generic_in_position_bit = 2;
	c->modbus.generic_alarm_bit = 3;
	c->modbus.generic_home_end_bit = 4;
	c->modbus.generic_alarm_reg = 0x101;
	c->modbus.generic_position_reg = 0x102;
	c->modbus.generic_target_reg = 0x110;
	c->modbus.generic_speed_reg = 0x112;
	c->modbus.generic_accel_reg = 0x114;
	c->modbus.generic_command_reg = 0x120;
	c->modbus.generic_start_bit = 0;
	c->modbus.generic_home_bit = 1;
	c->modbus.generic_stop_bit = 2;
	c->modbus.generic_reset_bit = 3;
	assert_int_equal(cfg_set(c, "modbus", "word_order", "low-first", NULL, 0), 0);
}

static void config_for(const struct peer *p)
{
	cfg_defaults(&cfg);
	assert_int_equal(cfg_set(&cfg, "turntable", "backend", "modbus", NULL, 0), 0);
	cfg.turntable.speed_dps = 90;
	cfg.turntable.accel_dps2 = 360;
	assert_int_equal(cfg_set(&cfg, "modbus", "profile", p->profile, NULL, 0), 0);
	cfg.modbus.response_timeout_ms = 100;
	cfg.modbus.retries = 2;
	if (p->rtu) {
		assert_int_equal(cfg_set(&cfg, "modbus", "transport", "rtu", NULL, 0), 0);
		snprintf(cfg.modbus.device, sizeof(cfg.modbus.device), "%s", p->client_dev);
		assert_int_equal(cfg_set(&cfg, "modbus", "parity", "none", NULL, 0), 0);   /* pyserial cannot keep E on a pty */
		assert_int_equal(cfg_set(&cfg, "modbus", "serial_mode", "rs485", NULL, 0), 0); /* fails on a pty: logged, ignored */
	} else {
		assert_int_equal(cfg_set(&cfg, "modbus", "transport", "tcp", NULL, 0), 0);
		strcpy(cfg.modbus.host, "127.0.0.1");
		cfg.modbus.port = p->port;
	}
	if (strcmp(p->profile, "generic") == 0)
		generic_map(&cfg);
	if (strcmp(p->profile, "cia402") == 0)
		assert_int_equal(cfg_set(&cfg, "modbus", "word_order", "low-first", NULL, 0), 0);
}

static const char *emu_args(const char *profile)
{
	return strcmp(profile, "oriental-az") == 0 ? "" : "--word-order low-first";
}

static struct tt *open_tt(void)
{
	char err[256];
	struct tt *t = tt_create(&cfg, NULL, err, sizeof(err));
	if (!t)
		fail_msg("tt_create: %s", err);
	assert_string_equal(tt_name(t), "modbus");
	return t;
}

/* Polls until the state is want (or a fault); returns the last status. */
static struct tt_status wait_for(struct tt *t, enum tt_state want, double timeout_s)
{
	struct tt_status st;
	int64_t end = clock_mono_us() + (int64_t)(timeout_s * 1e6);
	do {
		assert_int_equal(tt_poll(t, &st), 0);
		if (st.state == want || st.state == TT_FAULT)
			return st;
		sleep_ms(5);
	} while (clock_mono_us() < end);
	return st;
}

static void home_ok(struct tt *t)
{
	assert_int_equal(tt_home(t), 0);
	struct tt_status st = wait_for(t, TT_IN_POSITION, 10);
	if (st.state != TT_IN_POSITION)
		fail_msg("homing: %s (%s)", tt_state_name(st.state), st.fault);
	assert_true(st.homed);
	assert_near(st.position_deg, 0.0, 0.05);
}

static void move_ok(struct tt *t, struct peer *p, double deg)
{
	assert_int_equal(tt_move_to(t, deg), 0);
	struct tt_status st = wait_for(t, TT_IN_POSITION, 10);
	if (st.state != TT_IN_POSITION)
		fail_msg("move to %.1f: %s (%s)", deg, tt_state_name(st.state), st.fault);
	assert_near(st.commanded_deg, deg, 1e-9);
	assert_near(st.position_deg, deg, 0.05);   /* one step is 0.036° */
	/* the drive's own idea of where it is, in steps */
	assert_int_equal(emu_status(p, "position"), lround(deg * 10000 / 360.0));
	assert_int_equal(emu_status(p, "moving"), 0);
}

/* home, a sequence of moves, a stop in the middle of a long one */
static void run_motion(const char *profile, bool rtu)
{
	struct peer p;
	start_peer(&p, profile, rtu, emu_args(profile));
	config_for(&p);
	struct tt *t = open_tt();
	assert_int_equal(tt_move_to(t, 10), -EPERM);
	home_ok(t);
	assert_int_equal(emu_status(&p, "homed"), 1);
	/* 27.8 steps a degree: a 32-bit target reaches ±77 million degrees */
	char why[300];
	assert_int_equal(tt_reaches(t, 0, 350, why, sizeof(why)), 0);
	assert_int_equal(tt_reaches(t, 0, 1e8, why, sizeof(why)), -ERANGE);
	assert_non_null(strstr(why, "beyond the drive's 32-bit target register"));
	assert_int_equal(tt_move_to(t, -1e8), -ERANGE);
	struct tt_status before;
	assert_int_equal(tt_poll(t, &before), 0);
	assert_int_not_equal(before.state, TT_FAULT); /* a refused angle is no fault */
	const double seq[] = { 10, 20, 35.5, -15, 0 };
	for (size_t i = 0; i < sizeof(seq) / sizeof(seq[0]); i++)
		move_ok(t, &p, seq[i]);

	/* 180° at 90°/s takes two seconds: stop it after a fifth of one */
	assert_int_equal(tt_move_to(t, 180), 0);
	assert_int_equal(tt_move_to(t, 90), -EBUSY);
	sleep_ms(200);
	struct tt_status st;
	assert_int_equal(tt_poll(t, &st), 0);
	assert_int_equal(st.state, TT_MOVING);
	assert_int_equal(tt_stop(t), 0);
	assert_int_equal(tt_poll(t, &st), 0);
	assert_int_equal(st.state, TT_IDLE);
	assert_true(st.homed);
	sleep_ms(100);
	long stopped = emu_status(&p, "position");
	assert_int_equal(emu_status(&p, "moving"), 0);
	assert_true(stopped > 100 && stopped < 4000);   /* stopped on the way: 3.6° .. 144° */
	assert_int_equal(tt_poll(t, &st), 0);
	assert_near(st.position_deg, stopped * 360.0 / 10000, 0.05);
	move_ok(t, &p, 10);

	/* what a poll costs at rest (a status and a position read) */
	int64_t t0 = clock_mono_us(), worst = 0;
	for (int i = 0; i < 100; i++) {
		int64_t a = clock_mono_us();
		assert_int_equal(tt_poll(t, &st), 0);
		assert_int_equal(st.state, TT_IN_POSITION);
		if (clock_mono_us() - a > worst)
			worst = clock_mono_us() - a;
	}
	print_message("%s over %s: 100 polls, %.2f ms mean, %.2f ms worst\n", profile, rtu ? "RTU (pty)" : "TCP",
		      (double)(clock_mono_us() - t0) / 100e3, (double)worst / 1e3);
	tt_destroy(t);
	stop_peer(&p);
}

static void test_az_tcp(void **s) { run_motion("oriental-az", false); }
static void test_az_rtu(void **s) { run_motion("oriental-az", true); }
static void test_cia402_tcp(void **s) { run_motion("cia402", false); }
static void test_cia402_rtu(void **s) { run_motion("cia402", true); }
static void test_generic_tcp(void **s) { run_motion("generic", false); }
static void test_generic_rtu(void **s) { run_motion("generic", true); }

/* RTU to a slave id nobody has: silence, as on a real bus */
static void test_wrong_slave(void **s)
{
	struct peer p;
	struct tt_status st;
	start_peer(&p, "oriental-az", true, "");
	config_for(&p);
	cfg.modbus.slave = 2;
	struct tt *t = open_tt();
	assert_int_equal(tt_poll(t, &st), 0);
	assert_int_equal(st.state, TT_FAULT);
	if (!strstr(st.fault, "read status 0x007E: no answer (3 tries)"))
		fail_msg("fault: %s", st.fault);
	tt_destroy(t);
	stop_peer(&p);
}

/* an alarm in the middle of a move: TT_FAULT naming it; home resets it */
static void run_alarm(const char *profile, bool rtu, const char *code, const char *expect)
{
	struct peer p;
	char ans[64];
	start_peer(&p, profile, rtu, emu_args(profile));
	config_for(&p);
	struct tt *t = open_tt();
	home_ok(t);
	ctl(&p, ans, sizeof(ans), "alarm %s 0.1", code);
	assert_int_equal(tt_move_to(t, 90), 0);
	struct tt_status st = wait_for(t, TT_FAULT, 5);
	assert_int_equal(st.state, TT_FAULT);
	if (!strstr(st.fault, expect))
		fail_msg("fault '%s' does not say '%s'", st.fault, expect);
	assert_true(st.position_deg > 1 && st.position_deg < 89);   /* stopped part way */
	assert_int_equal(tt_move_to(t, 10), -EIO);
	/* still faulted, without bus traffic */
	assert_int_equal(tt_poll(t, &st), 0);
	assert_int_equal(st.state, TT_FAULT);
	assert_true(emu_status(&p, "alarm") != 0);
	/* the reset is said, with the alarm it clears (the journal keeps it) */
	fflush(stderr);
	char logf[] = "/tmp/tofmosaic-log.XXXXXX";
	int lfd = mkstemp(logf), saved = dup(2);
	assert_true(lfd >= 0 && saved >= 0);
	dup2(lfd, 2);
	home_ok(t);
	fflush(stderr);
	dup2(saved, 2);
	close(saved);
	char said[1024] = "";
	ssize_t n = pread(lfd, said, sizeof(said) - 1, 0);
	said[n > 0 ? n : 0] = '\0';
	close(lfd);
	unlink(logf);
	if (!strstr(said, "reset by homing") || !strstr(said, expect + (strncmp(expect, "drive alarm ", 12) ? 0 : 12)))
		fail_msg("homing did not say which alarm it reset: '%s'", said);
	assert_int_equal(emu_status(&p, "alarm"), 0);
	assert_true(emu_status(&p, "resets") >= 1);
	assert_int_equal(tt_poll(t, &st), 0);
	assert_string_equal(st.fault, "");
	move_ok(t, &p, 20);
	tt_destroy(t);
	stop_peer(&p);
}

static void test_alarm_az_tcp(void **s) { run_alarm("oriental-az", false, "0x30", "drive alarm 0x30: overload"); }
static void test_alarm_az_rtu(void **s) { run_alarm("oriental-az", true, "0x10", "excessive position deviation"); }
static void test_alarm_cia402(void **s) { run_alarm("cia402", false, "0x2310", "0x2310: continuous overcurrent"); }
static void test_alarm_generic(void **s) { run_alarm("generic", true, "7", "drive alarm 0x07"); }

/* a drive that stops answering: each poll is bounded, retries, then faults */
static void run_silent(bool rtu)
{
	struct peer p;
	char ans[64];
	start_peer(&p, "oriental-az", rtu, "");
	config_for(&p);
	cfg.modbus.response_timeout_ms = 50;
	struct tt *t = open_tt();
	home_ok(t);
	ctl(&p, ans, sizeof(ans), "silent on");
	struct tt_status st;
	int64_t t0 = clock_mono_us();
	assert_int_equal(tt_poll(t, &st), 0);
	double took_ms = (double)(clock_mono_us() - t0) / 1000.0;
	assert_int_equal(st.state, TT_FAULT);
	if (!strstr(st.fault, "no answer (3 tries)"))
		fail_msg("fault: %s", st.fault);
	/* three tries of 50 ms (on RTU each followed by 50 ms for a quiet
	 * line), within the bound of a poll */
	const int per_try_ms = rtu ? 2 * 50 : 50;
	assert_true(took_ms >= 3 * 50 - 5);
	assert_true(took_ms <= 3 * 3 * per_try_ms + 100);
	print_message("silent drive: fault after %.0f ms: %s\n", took_ms, st.fault);
	/* a command to a silent drive fails as boundedly */
	t0 = clock_mono_us();
	assert_true(tt_home(t) < 0);
	assert_true(clock_mono_us() - t0 < 3 * per_try_ms * 1000 + 100000);
	ctl(&p, ans, sizeof(ans), "silent off");
	home_ok(t);
	move_ok(t, &p, 10);
	tt_destroy(t);
	stop_peer(&p);
}

/* A drive that answers late on a serial line: each reply comes after its
 * request timed out, and must not be taken for the answer to a later
 * request of the same shape. While the delay lasts the poll faults with
 * "no answer"; once it is lifted, the very next commands and polls are
 * answered by their own replies (no stale one in the line). */
static void test_late_replies_rtu(void **s)
{
	struct peer p;
	char ans[64];
	start_peer(&p, "oriental-az", true, "");
	config_for(&p);
	cfg.modbus.response_timeout_ms = 60;
	struct tt *t = open_tt();
	home_ok(t);
	move_ok(t, &p, 5);
	ctl(&p, ans, sizeof(ans), "delay 90");
	struct tt_status st;
	assert_int_equal(tt_poll(t, &st), 0);
	assert_int_equal(st.state, TT_FAULT);
	if (!strstr(st.fault, "no answer"))
		fail_msg("fault: %s", st.fault);
	/* the drive's state changes while late replies of the old state are
	 * still on the line: an alarm raised, then the delay lifted */
	ctl(&p, ans, sizeof(ans), "alarm 0x30 now");
	ctl(&p, ans, sizeof(ans), "delay 0");
	/* the first commands after the delay: each answered by its own reply.
	 * A stale status (no alarm) taken for the fresh one would skip the
	 * reset and send ZHOME to a drive in alarm */
	home_ok(t);
	for (int k = 1; k <= 3; k++) {
		move_ok(t, &p, 10.0 * k);
		assert_int_equal(tt_poll(t, &st), 0);
		if (st.state != TT_IN_POSITION || fabs(st.position_deg - 10.0 * k) > 0.5)
			fail_msg("after the late replies, move %d: state %s at %.3f deg (%s)", k, tt_state_name(st.state),
				 st.position_deg, st.fault);
	}
	tt_destroy(t);
	stop_peer(&p);
}

static void test_silent_tcp(void **s) { run_silent(false); }
static void test_silent_rtu(void **s) { run_silent(true); }

/* exception answers are the drive's decision: a clear fault, no retries */
static void run_exceptions(bool rtu)
{
	struct peer p;
	char ans[64];
	start_peer(&p, "oriental-az", rtu, "");
	config_for(&p);
	struct tt *t = open_tt();
	home_ok(t);
	long before = emu_status(&p, "requests");
	ctl(&p, ans, sizeof(ans), "exception 4 1");
	assert_true(tt_move_to(t, 30) < 0);
	struct tt_status st;
	assert_int_equal(tt_poll(t, &st), 0);
	assert_int_equal(st.state, TT_FAULT);
	if (!strstr(st.fault, "write direct data 0x0058: exception 04"))
		fail_msg("fault: %s", st.fault);
	assert_int_equal(emu_status(&p, "requests") - before, 1);   /* not retried */
	home_ok(t);
	move_ok(t, &p, 30);
	ctl(&p, ans, sizeof(ans), "exception 6");
	assert_int_equal(tt_poll(t, &st), 0);
	assert_int_equal(st.state, TT_FAULT);
	if (!strstr(st.fault, "read status 0x007E: exception 06"))
		fail_msg("fault: %s", st.fault);
	ctl(&p, ans, sizeof(ans), "exception off");
	tt_destroy(t);
	stop_peer(&p);
}

static void test_exceptions_tcp(void **s) { run_exceptions(false); }
static void test_exceptions_rtu(void **s) { run_exceptions(true); }

/* a register the drive does not have: its own exception 02 */
static void test_unknown_register(void **s)
{
	struct peer p;
	struct tt_status st;
	start_peer(&p, "generic", false, emu_args("generic"));
	config_for(&p);
	cfg.modbus.generic_status_reg = 0x200;
	struct tt *t = open_tt();
	assert_int_equal(tt_poll(t, &st), 0);
	assert_int_equal(st.state, TT_FAULT);
	if (!strstr(st.fault, "read status 0x0200: exception 02 (Illegal data address)"))
		fail_msg("fault: %s", st.fault);
	tt_destroy(t);
	stop_peer(&p);
}

/* corrupt answers: one is retried away; a run of them faults */
static void run_corrupt(bool rtu, const char *expect)
{
	struct peer p;
	char ans[64];
	start_peer(&p, "oriental-az", rtu, "");
	config_for(&p);
	struct tt *t = open_tt();
	home_ok(t);
	ctl(&p, ans, sizeof(ans), "corrupt 1");
	struct tt_status st;
	assert_int_equal(tt_poll(t, &st), 0);
	assert_int_equal(st.state, TT_IN_POSITION);
	assert_int_equal(emu_status(&p, "corrupted"), 1);
	move_ok(t, &p, 15);
	ctl(&p, ans, sizeof(ans), "corrupt on");
	assert_int_equal(tt_poll(t, &st), 0);
	assert_int_equal(st.state, TT_FAULT);
	if (!strstr(st.fault, expect) || !strstr(st.fault, "(3 tries)"))
		fail_msg("fault: %s", st.fault);
	print_message("corrupt answers: %s\n", st.fault);
	ctl(&p, ans, sizeof(ans), "corrupt off");
	home_ok(t);
	tt_destroy(t);
	stop_peer(&p);
}

static void test_corrupt_rtu(void **s) { run_corrupt(true, "Invalid CRC"); }
static void test_corrupt_tcp(void **s) { run_corrupt(false, "Invalid data"); }

/* the drive restarts: the next transaction reconnects by itself */
static void test_reconnect(void **s)
{
	struct peer p;
	start_peer(&p, "oriental-az", false, "");
	config_for(&p);
	struct tt *t = open_tt();
	home_ok(t);
	stop_pid(&p.emu);
	start_emulator(&p, p.port, "");
	struct tt_status st;
	assert_int_equal(tt_poll(t, &st), 0);
	assert_true(st.state != TT_FAULT);
	home_ok(t);   /* a new drive has forgotten its home */
	move_ok(t, &p, 5);
	/* gone for good: bounded, then a fault naming the connection */
	stop_pid(&p.emu);
	assert_int_equal(tt_poll(t, &st), 0);
	assert_int_equal(st.state, TT_FAULT);
	if (!strstr(st.fault, "Connection refused"))
		fail_msg("fault: %s", st.fault);
	tt_destroy(t);
	stop_peer(&p);
}

static void test_bad_config(void **s)
{
	char err[512];
	cfg_defaults(&cfg);
	assert_int_equal(cfg_set(&cfg, "turntable", "backend", "modbus", NULL, 0), 0);
	strcpy(cfg.modbus.device, "/nonexistent/ttyUSB9");
	assert_null(tt_create(&cfg, NULL, err, sizeof(err)));
	assert_non_null(strstr(err, "cannot open slave 1 on /nonexistent/ttyUSB9"));

	assert_int_equal(cfg_set(&cfg, "modbus", "profile", "generic", NULL, 0), 0);
	assert_null(tt_create(&cfg, NULL, err, sizeof(err)));
	assert_int_equal(errno, EINVAL);
	assert_non_null(strstr(err, "profile generic needs [modbus] generic_status_reg"));

	assert_int_equal(cfg_set(&cfg, "modbus", "profile", "oriental-az", NULL, 0), 0);
	cfg.modbus.retries = 5;
	cfg.modbus.response_timeout_ms = 500;
	assert_null(tt_create(&cfg, NULL, err, sizeof(err)));
	/* RTU: each timeout followed by as long a wait for a quiet line */
	assert_non_null(strstr(err, "x 2 (RTU: a quiet line after a timeout) = 18000 ms, more than the 2000 ms"));

	/* the AZ's ranges, named by the keys that set them: a 10000-step motor
	 * geared 1000:1 is 27778 steps a degree, so 216 deg/s is 6 MHz, past
	 * the drive's 4 MHz */
	cfg.modbus.retries = 2;
	cfg.modbus.response_timeout_ms = 100;
	cfg.modbus.steps_per_rev = 10000;
	cfg.modbus.gear_ratio = 1000;
	cfg.turntable.speed_dps = 216;
	assert_null(tt_create(&cfg, NULL, err, sizeof(err)));
	assert_int_equal(errno, EINVAL);
	assert_non_null(strstr(err, "[turntable] speed_dps = 216"));
	assert_non_null(strstr(err, "6000000 Hz"));
	assert_non_null(strstr(err, "4000000 Hz"));
	cfg.turntable.speed_dps = 30;
	cfg.turntable.accel_dps2 = 40000;
	assert_null(tt_create(&cfg, NULL, err, sizeof(err)));
	assert_non_null(strstr(err, "[turntable] accel_dps2 = 40000"));
	cfg.turntable.accel_dps2 = 60;

	/* a 32-bit target at 27.8 million steps a degree (CiA-402 has no
	 * speed limit of its own) reaches 77.3°: a scan of 9 x 10° does not */
	assert_int_equal(cfg_set(&cfg, "modbus", "profile", "cia402", NULL, 0), 0);
	cfg.modbus.steps_per_rev = 10000000;
	cfg.scan.stops = 9;
	assert_null(tt_create(&cfg, NULL, err, sizeof(err)));
	assert_int_equal(errno, EINVAL);
	assert_non_null(strstr(err, "[scan] start_deg = 0, stops = 9, step_deg = 10 goes to 80.00°"));
	assert_non_null(strstr(err, "32-bit target register (±2147483647 steps, ±77.31°)"));
	cfg.scan.stops = 8;
	cfg.modbus.steps_per_rev = 10000;
	cfg.modbus.gear_ratio = 1;

	/* a generic drive with 16-bit registers: 27.8 steps a degree reaches
	 * 1179.6°, and 30°/s is 833 Hz, ×100 past 65535 */
	assert_int_equal(cfg_set(&cfg, "modbus", "profile", "generic", NULL, 0), 0);
	generic_map(&cfg);
	cfg.modbus.generic_wide = false;
	cfg.modbus.generic_speed_scale = 100;
	assert_null(tt_create(&cfg, NULL, err, sizeof(err)));
	assert_int_equal(errno, EINVAL);
	assert_non_null(strstr(err, "[turntable] speed_dps = 30"));
	assert_non_null(strstr(err, "generic_speed_scale = 100 is 83333, beyond the speed register's 65535 (16 bits"));
	cfg.modbus.generic_speed_scale = 1;
	cfg.scan.start_deg = -360;
	cfg.scan.stops = 200;
	assert_null(tt_create(&cfg, NULL, err, sizeof(err)));
	assert_non_null(strstr(err, "goes to 1630.00°"));
	assert_non_null(strstr(err, "16-bit target register (generic_wide = false) (±32767 steps, ±1179.61°)"));
	cfg.scan.start_deg = 0;
	cfg.scan.stops = 8;
	cfg.modbus.generic_wide = true;
	assert_int_equal(cfg_set(&cfg, "modbus", "profile", "oriental-az", NULL, 0), 0);

	/* nothing listens on port 1 of loopback */
	cfg.modbus.retries = 2;
	cfg.modbus.response_timeout_ms = 100;
	assert_int_equal(cfg_set(&cfg, "modbus", "transport", "tcp", NULL, 0), 0);
	cfg.modbus.port = 1;
	assert_null(tt_create(&cfg, NULL, err, sizeof(err)));
	assert_non_null(strstr(err, "127.0.0.1:1: Connection refused"));
}

/* Every code of the AZ manual's alarm list has its name: none prints as a
 * bare number (68h is the AZ's HWTO input, not an emergency stop). */
static void test_az_alarm_names(void **s)
{
	(void)s;
	const struct mb_profile *az = mb_profile_find("oriental-az");
	assert_non_null(az);
	static const uint32_t listed[] = { 0x10, 0x20, 0x21, 0x22, 0x23, 0x25, 0x26, 0x28, 0x2A, 0x30, 0x31,
					   0x33, 0x34, 0x41, 0x42, 0x43, 0x44, 0x45, 0x4A, 0x51, 0x53, 0x60,
					   0x61, 0x62, 0x63, 0x64, 0x66, 0x67, 0x68, 0x6A, 0x6D, 0x70, 0x71,
					   0x72, 0x81, 0x83, 0x84, 0x85, 0x8E, 0xF0 };
	for (size_t i = 0; i < sizeof(listed) / sizeof(listed[0]); i++) {
		const char *t = az->alarm_text(listed[i]);
		if (!t)
			fail_msg("AZ alarm 0x%02X has no name", listed[i]);
	}
	assert_non_null(strstr(az->alarm_text(0x68), "HWTO"));
	assert_null(az->alarm_text(0x99));
}

/* the example for an AZ on RS-485 loads and says what its comments say */
static void test_example_config(void **s)
{
	char err[512];
	struct tm_config c;
	cfg_defaults(&c);
	if (cfg_load(&c, "conf/examples/oriental-az-rs485.conf", err, sizeof(err), NULL) != 0)
		fail_msg("%s", err);
	assert_string_equal(tt_backend_name(&c), "modbus");
	assert_string_equal(cfg_label(&c, "modbus", "profile"), "oriental-az");
	assert_int_equal(c.modbus.transport, CFG_MB_RTU);
	assert_int_equal(c.modbus.parity, CFG_MB_PARITY_EVEN);
	assert_int_equal(c.modbus.serial_mode, CFG_MB_SERIAL_RS485);
	assert_int_equal(c.modbus.baud, 115200);
	assert_int_equal((c.modbus.retries + 1) * 3 * c.modbus.response_timeout_ms, 900);
}

int main(void)
{
	signal(SIGPIPE, SIG_IGN);
	/* TM_TEST_FILTER=test_az_* runs only those */
	if (getenv("TM_TEST_FILTER"))
		cmocka_set_test_filter(getenv("TM_TEST_FILTER"));
	const struct CMUnitTest tests[] = {
		cmocka_unit_test_teardown(test_bad_config, kill_children),
		cmocka_unit_test(test_example_config),
		cmocka_unit_test(test_az_alarm_names),
		cmocka_unit_test_teardown(test_late_replies_rtu, kill_children),
		cmocka_unit_test_teardown(test_az_tcp, kill_children),
		cmocka_unit_test_teardown(test_az_rtu, kill_children),
		cmocka_unit_test_teardown(test_cia402_tcp, kill_children),
		cmocka_unit_test_teardown(test_cia402_rtu, kill_children),
		cmocka_unit_test_teardown(test_generic_tcp, kill_children),
		cmocka_unit_test_teardown(test_generic_rtu, kill_children),
		cmocka_unit_test_teardown(test_alarm_az_tcp, kill_children),
		cmocka_unit_test_teardown(test_alarm_az_rtu, kill_children),
		cmocka_unit_test_teardown(test_alarm_cia402, kill_children),
		cmocka_unit_test_teardown(test_alarm_generic, kill_children),
		cmocka_unit_test_teardown(test_silent_tcp, kill_children),
		cmocka_unit_test_teardown(test_silent_rtu, kill_children),
		cmocka_unit_test_teardown(test_wrong_slave, kill_children),
		cmocka_unit_test_teardown(test_exceptions_tcp, kill_children),
		cmocka_unit_test_teardown(test_exceptions_rtu, kill_children),
		cmocka_unit_test_teardown(test_unknown_register, kill_children),
		cmocka_unit_test_teardown(test_corrupt_rtu, kill_children),
		cmocka_unit_test_teardown(test_corrupt_tcp, kill_children),
		cmocka_unit_test_teardown(test_reconnect, kill_children),
	};
	return cmocka_run_group_tests(tests, NULL, NULL);
}

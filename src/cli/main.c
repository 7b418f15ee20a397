/* main.c - tofmosaic, the command-line tool. Subcommands are a table;
 * later issues add scan, process, import, calibrate, ... as rows.
 *
 * Exit codes: 0 done, 1 the work failed (e.g. a damaged scan), 2 usage. */
#include <errno.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "tofmosaic/frame.h"
#include "tofmosaic/store.h"

static int cmd_info(int argc, char **argv);

static const struct command {
	const char *name, *args, *help;
	int (*run)(int argc, char **argv);
} commands[] = {
	{ "info", "SCAN_DIR", "check a scan directory (every file) and summarise it", cmd_info },
};

static void usage(FILE *out)
{
	fprintf(out, "Usage: tofmosaic COMMAND [ARG]...\n\nCommands:\n");
	for (size_t i = 0; i < sizeof(commands) / sizeof(commands[0]); i++)
		fprintf(out, "  %-10s %-12s %s\n", commands[i].name, commands[i].args, commands[i].help);
	fprintf(out, "\n  --help, --version\n\nExit: 0 done, 1 failed, 2 usage.\n");
}

/* Opens the scan and loads every frame, so that a damaged file anywhere is
 * found; prints one summary line per frame. */
static int cmd_info(int argc, char **argv)
{
	if (argc != 2) {
		fprintf(stderr, "usage: tofmosaic info SCAN_DIR\n");
		return 2;
	}
	char err[1024];
	struct scan *s = scan_open(argv[1], err, sizeof(err));
	if (!s) {
		fprintf(stderr, "tofmosaic: %s\n", err);
		return 1;
	}
	const struct tm_intrinsics *in = &s->intr;
	printf("scan %s: %d frames, %s\n", s->dir, s->nframes, s->complete ? "complete" : "INCOMPLETE");
	printf("camera %dx%d fx %.2f fy %.2f cx %.2f cy %.2f k1 %.3f k2 %.3f p1 %.4f p2 %.4f k3 %.3f\n",
	       in->width, in->height, in->fx, in->fy, in->cx, in->cy,
	       in->dist[0], in->dist[1], in->dist[2], in->dist[3], in->dist[4]);
	struct tm_frame *f = tm_frame_new(in->width, in->height, true);
	if (!f) {
		scan_close(s);
		return 1;
	}
	int bad = 0;
	size_t npx = (size_t)in->width * (size_t)in->height;
	for (int i = 0; i < s->nframes; i++) {
		if (scan_load_frame(s, i, f, err, sizeof(err)) < 0) {
			fprintf(stderr, "tofmosaic: %s\n", err);
			bad++;
			continue;
		}
		size_t valid = 0;
		for (size_t p = 0; p < npx; p++)
			valid += f->depth[p] != 0;
		printf("frame %4u  utime %lld  angle %s%8.3f  valid depth %5.1f %%\n", f->index,
		       (long long)f->utime, f->has_angle ? "" : "(none)", f->has_angle ? f->angle_deg : 0.0,
		       100.0 * (double)valid / (double)npx);
	}
	tm_frame_free(f);
	scan_close(s);
	return bad ? 1 : 0;
}

int main(int argc, char **argv)
{
	if (argc < 2) {
		usage(stderr);
		return 2;
	}
	if (strcmp(argv[1], "--help") == 0 || strcmp(argv[1], "-h") == 0 || strcmp(argv[1], "help") == 0) {
		usage(stdout);
		return 0;
	}
	if (strcmp(argv[1], "--version") == 0 || strcmp(argv[1], "-V") == 0) {
		printf("tofmosaic %s\n", TM_VERSION);
		return 0;
	}
	for (size_t i = 0; i < sizeof(commands) / sizeof(commands[0]); i++)
		if (strcmp(argv[1], commands[i].name) == 0)
			return commands[i].run(argc - 1, argv + 1);
	fprintf(stderr, "tofmosaic: unknown command '%s'\n", argv[1]);
	usage(stderr);
	return 2;
}

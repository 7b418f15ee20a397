/* main.c - tofmosaic, the command-line tool. Subcommands are a table;
 * later issues add scan, process, ... as rows.
 *
 * Exit codes: 0 done, 1 the work failed (e.g. a damaged scan) or the daemon
 * refused, 2 usage, 3 no daemon answered within --timeout, 4 the scan the
 * daemon ran failed or was aborted, 5 the scan took every frame but its
 * registration or mosaic failed. */
#include <errno.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "cli/commands.h"

static const struct command {
	const char *name, *args, *help;
	int (*run)(int argc, char **argv);
} commands[] = {
	{ "scan", "", "start a scan on the daemon, follow it, print its directory (--stops, --step, --projection)",
	  cmd_scan },
	{ "abort", "", "abort the daemon's scan", cmd_abort },
	{ "home", "", "home the turntable (when no scan runs)", cmd_home },
	{ "status", "", "the daemon's status, once", cmd_status },
	{ "watch", "", "the daemon's status as it changes, until Ctrl-C (--count N)", cmd_watch },
	{ "list", "", "the scans on disk under [store] root", cmd_list },
	{ "info", "SCAN_DIR", "check a scan directory (every file) and summarise it", cmd_info },
	{ "process", "SCAN_DIR", "register the frames: write poses.txt and registration.json", cmd_process },
	{ "import", "FILE...", "recorded SR4000 frames into a new scan (--from bdat|mesa-dat --out DIR)",
	  cmd_import },
	{ "calibrate", "SCAN_DIR", "fit the turntable axis to a processed scan's poses (--out FILE, --in-scan)",
	  cmd_calibrate },
	{ "mosaic", "SCAN_DIR", "the depth mosaic from the scan's poses (--poses FILE, --projection P)", cmd_mosaic },
	{ "pixel", "SCAN_DIR U V", "the 3D point of mosaic pixel (U, V)", cmd_pixel },
	{ "export", "SCAN_DIR OUT_DIR", "every frame's points and the mosaic's as records for NumPy or E57 (--points)",
	  cmd_export },
	{ "selftest", "", "check every configured part of the box and say how to fix a failure",
	  cmd_selftest },
	{ "keygen", "", "make the box's command key ([commands] secret_file) if there is none", cmd_keygen },
};

static void usage(FILE *out)
{
	fprintf(out, "Usage: tofmosaic COMMAND [ARG]...\n\nCommands:\n");
	for (size_t i = 0; i < sizeof(commands) / sizeof(commands[0]); i++)
		fprintf(out, "  %-10s %-12s %s\n", commands[i].name, commands[i].args, commands[i].help);
	fprintf(out, "\n  --help, --version; COMMAND --help: its usage\n"
		"  scan, abort, home, status, watch: --config FILE, --timeout S, --json; list: --config FILE, --json\n\n"
		"Exit: 0 done, 1 failed or refused, 2 usage, 3 no daemon answered, 4 the scan failed or was aborted,\n"
		"      5 every frame taken but the registration or the mosaic failed.\n");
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

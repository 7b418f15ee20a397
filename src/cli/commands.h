/* commands.h - the tofmosaic subcommands, one file each in src/cli/.
 * Each takes argv with argv[0] = the subcommand's name and returns the
 * process exit code: 0 done, 1 the work failed, 2 usage; the daemon's
 * clients add 3 (no daemon answered) and 4 (the scan failed): remote.c. */
#ifndef TOFMOSAIC_CLI_COMMANDS_H
#define TOFMOSAIC_CLI_COMMANDS_H

int cmd_info(int argc, char **argv);
int cmd_process(int argc, char **argv);
int cmd_import(int argc, char **argv);
int cmd_calibrate(int argc, char **argv);
int cmd_mosaic(int argc, char **argv);
int cmd_pixel(int argc, char **argv);
int cmd_export(int argc, char **argv);
int cmd_selftest(int argc, char **argv);
int cmd_keygen(int argc, char **argv);
/* remote.c: the daemon over LCM, and the scans on disk */
int cmd_scan(int argc, char **argv);
int cmd_abort(int argc, char **argv);
int cmd_home(int argc, char **argv);
int cmd_status(int argc, char **argv);
int cmd_watch(int argc, char **argv);
int cmd_list(int argc, char **argv);

#endif

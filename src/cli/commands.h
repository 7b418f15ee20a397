/* commands.h - the tofmosaic subcommands, one file each in src/cli/.
 * Each takes argv with argv[0] = the subcommand's name and returns the
 * process exit code: 0 done, 1 the work failed, 2 usage. */
#ifndef TOFMOSAIC_CLI_COMMANDS_H
#define TOFMOSAIC_CLI_COMMANDS_H

int cmd_info(int argc, char **argv);
int cmd_process(int argc, char **argv);
int cmd_import(int argc, char **argv);
int cmd_calibrate(int argc, char **argv);
int cmd_mosaic(int argc, char **argv);
int cmd_pixel(int argc, char **argv);
int cmd_selftest(int argc, char **argv);

#endif

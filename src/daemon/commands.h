/* commands.h - the daemon's side of PREFIX_COMMAND: every command is
 * checked (src/bus/command.c), then acted on through the scan controller,
 * and answered on the status channel. Main thread only. */
#ifndef TOFMOSAIC_DAEMON_COMMANDS_H
#define TOFMOSAIC_DAEMON_COMMANDS_H

#include <stddef.h>

struct bus;
struct scan_ctl;
struct tm_config;
struct tt;
struct daemon_commands;

/* Subscribes to PREFIX_COMMAND. cfg is read again for every command (the
 * limits follow a reload); the policy and the secret are fixed here. NULL
 * with errno set and the reason in err: a secret file that is needed but
 * missing, or readable by others, stops the daemon. */
struct daemon_commands *dcmd_new(const struct tm_config *cfg, struct bus *bus, struct scan_ctl *scan,
				 struct tt *tt, char *err, size_t errlen);
void dcmd_free(struct daemon_commands *dc);

/* From the daemon's status timer: sums up what a flood left unsaid soon
 * after its second is over, not at the next command. */
void dcmd_tick(struct daemon_commands *dc);

#endif

/* lcm_log_check - decodes an lcm-logger log of the daemon's traffic and
 * checks it: every message on PREFIX_FRAME / PREFIX_STATUS decodes, every
 * frame's images unpack, and (with a scan directory) each frame equals the
 * PNGs written for it. Prints one summary line:
 *
 *   frames N poses P mosaics K statuses M states a,b,c...
 *
 * followed by a "last_error: ..." line for each distinct last_error the
 * statuses carried. With --scan-log (a scan's own DIR/bus.lcmlog) it also
 * checks the order: nothing but the daemon's four channels, events numbered
 * from 0 with non-decreasing times, the frames 0..N-1 in turn and all of
 * this scan, each pose after its frame, the mosaic after the last frame,
 * the last status counting the scan (completed or failed),
 * the first status homing and the last idle.
 *
 * Exit 0 when everything decoded and matched, 1 otherwise. */
#include <lcm/eventlog.h>
#include <stdbool.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "bus/image.h"
#include "tofmosaic/store/store.h"
#include "tofmosaic_frame_t.h"
#include "tofmosaic_mosaic_t.h"
#include "tofmosaic_pose_t.h"
#include "tofmosaic_status_t.h"

static int ends_with(const char *s, const char *suffix)
{
	size_t a = strlen(s), b = strlen(suffix);
	return a >= b && strcmp(s + a - b, suffix) == 0;
}

int main(int argc, char **argv)
{
	bool scan_log = argc > 1 && strcmp(argv[1], "--scan-log") == 0;
	if (scan_log) {
		argv++;
		argc--;
	}
	if (argc < 2 || argc > 3 || (scan_log && argc != 3)) {
		fprintf(stderr, "usage: lcm_log_check [--scan-log] LOG [SCAN_DIR]\n");
		return 2;
	}
	lcm_eventlog_t *log = lcm_eventlog_create(argv[1], "r");
	if (!log) {
		fprintf(stderr, "lcm_log_check: cannot open %s\n", argv[1]);
		return 1;
	}
	char err[1024];
	struct scan *scan = NULL;
	struct tm_frame *disk = NULL;
	if (argc == 3) {
		scan = scan_open(argv[2], err, sizeof(err));
		if (!scan) {
			fprintf(stderr, "lcm_log_check: %s\n", err);
			return 1;
		}
		disk = tm_frame_new(scan->intr.width, scan->intr.height, true);
	}
	int frames = 0, poses = 0, mosaics = 0, statuses = 0, bad = 0, last_state = -1;
	int first_counted = 0, last_counted = 0;   /* scans_completed + scans_failed */
	char states[512] = "", errors[8][600];
	int nerrors = 0, first_state = -1, next_frame = 0, mosaic_after = -1;
	int64_t last_ts = INT64_MIN, next_num = 0;
	const char *id = scan ? strrchr(scan->dir, '/') : NULL;
	id = id ? id + 1 : scan ? scan->dir : NULL;
	lcm_eventlog_event_t *ev;
	while ((ev = lcm_eventlog_read_next_event(log))) {
		if (scan_log && (ev->eventnum != next_num++ || ev->timestamp < last_ts)) {
			fprintf(stderr, "event %lld: out of order (expected number %lld, time after %lld)\n",
				(long long)ev->eventnum, (long long)next_num - 1, (long long)last_ts);
			bad++;
		}
		last_ts = ev->timestamp;
		if (ends_with(ev->channel, "_FRAME")) {
			tofmosaic_frame_t m;
			if (tofmosaic_frame_t_decode(ev->data, 0, ev->datalen, &m) < 0) {
				fprintf(stderr, "frame message %lld does not decode\n", (long long)ev->eventnum);
				bad++;
			} else {
				size_t n = (size_t)m.depth.width * (size_t)m.depth.height;
				uint16_t *d = malloc(n * 2), *a = malloc(n * 2), *c = malloc(n * 2);
				if (image_unpack16(&m.depth, m.depth.width, m.depth.height, d, err, sizeof(err)) < 0 ||
				    image_unpack16(&m.amplitude, m.depth.width, m.depth.height, a, err, sizeof(err)) < 0 ||
				    image_unpack16(&m.confidence, m.depth.width, m.depth.height, c, err, sizeof(err)) < 0) {
					fprintf(stderr, "frame %d: %s\n", m.index, err);
					bad++;
				} else if (scan_log && (m.index != next_frame || strcmp(m.scan_id, id) != 0)) {
					fprintf(stderr, "frame %d of scan %s: expected frame %d of %s\n", m.index, m.scan_id,
						next_frame, id);
					bad++;
				}
				if (scan_log)
					next_frame = m.index + 1;
				if (scan) {
					int i = -1;
					for (int k = 0; k < scan->nframes; k++)
						if (scan->frames[k].index == m.index)
							i = k;
					if (i < 0 || scan_load_frame(scan, i, disk, err, sizeof(err)) < 0) {
						fprintf(stderr, "frame %d: not in the scan directory %s\n", m.index, err);
						bad++;
					} else if (memcmp(disk->depth, d, n * 2) || memcmp(disk->amplitude, a, n * 2) ||
						   memcmp(disk->confidence, c, n * 2) || disk->utime != m.utime) {
						fprintf(stderr, "frame %d: differs from its PNGs on disk\n", m.index);
						bad++;
					}
				}
				free(d);
				free(a);
				free(c);
				frames++;
				tofmosaic_frame_t_decode_cleanup(&m);
			}
		} else if (ends_with(ev->channel, "_MOSAIC")) {
			tofmosaic_mosaic_t m;
			if (tofmosaic_mosaic_t_decode(ev->data, 0, ev->datalen, &m) < 0) {
				fprintf(stderr, "mosaic message %lld does not decode\n", (long long)ev->eventnum);
				bad++;
			} else {
				size_t n = (size_t)m.range.width * (size_t)m.range.height;
				uint16_t *px = malloc(n * 2 + 2);
				if (!px || image_unpack16(&m.range, m.range.width, m.range.height, px, err, sizeof(err)) < 0) {
					fprintf(stderr, "mosaic: %s\n", err);
					bad++;
				}
				free(px);
				mosaics++;
				mosaic_after = next_frame;
				tofmosaic_mosaic_t_decode_cleanup(&m);
			}
		} else if (ends_with(ev->channel, "_POSE")) {
			tofmosaic_pose_t m;
			if (tofmosaic_pose_t_decode(ev->data, 0, ev->datalen, &m) < 0) {
				fprintf(stderr, "pose message %lld does not decode\n", (long long)ev->eventnum);
				bad++;
			} else {
				double n = m.global_q[0] * m.global_q[0] + m.global_q[1] * m.global_q[1] +
					   m.global_q[2] * m.global_q[2] + m.global_q[3] * m.global_q[3];
				if (n < 0.999999 || n > 1.000001 || (m.method < 1 && m.reference_index >= 0)) {
					fprintf(stderr, "pose %d: not a unit quaternion or no method\n", m.index);
					bad++;
				}
				if (scan_log && (m.index >= next_frame || strcmp(m.scan_id, id) != 0)) {
					fprintf(stderr, "pose %d of scan %s before its frame\n", m.index, m.scan_id);
					bad++;
				}
				poses++;
				tofmosaic_pose_t_decode_cleanup(&m);
			}
		} else if (ends_with(ev->channel, "_STATUS")) {
			tofmosaic_status_t m;
			if (tofmosaic_status_t_decode(ev->data, 0, ev->datalen, &m) < 0) {
				fprintf(stderr, "status message %lld does not decode\n", (long long)ev->eventnum);
				bad++;
			} else {
				statuses++;
				if (first_state < 0) {
					first_state = m.state;
					first_counted = m.scans_completed + m.scans_failed;
				}
				last_counted = m.scans_completed + m.scans_failed;
				int e = 0;
				while (e < nerrors && strcmp(errors[e], m.last_error) != 0)
					e++;
				if (m.last_error[0] && e == nerrors && nerrors < 8)
					snprintf(errors[nerrors++], sizeof(errors[0]), "%s", m.last_error);
				if (m.state != last_state && strlen(states) + strlen(m.state_name) + 2 < sizeof(states)) {
					if (states[0])
						strcat(states, ",");
					strcat(states, m.state_name);
					last_state = m.state;
				}
				tofmosaic_status_t_decode_cleanup(&m);
			}
		} else if (scan_log) {
			fprintf(stderr, "event %lld: channel %s is not the daemon's\n", (long long)ev->eventnum,
				ev->channel);
			bad++;
		}
		lcm_eventlog_free_event(ev);
	}
	if (scan_log && (first_state != TOFMOSAIC_STATUS_T_STATE_HOMING || last_state != TOFMOSAIC_STATUS_T_STATE_IDLE ||
			 (mosaics && mosaic_after != scan->planned))) {
		fprintf(stderr, "the log does not run from homing to idle (%s) or the mosaic came early\n", states);
		bad++;
	}
	if (scan_log && statuses && last_counted <= first_counted) {
		/* a replayed log must show its scan ended, counted */
		fprintf(stderr, "the log's last status does not count the scan (completed + failed %d, as at its start)\n",
			last_counted);
		bad++;
	}
	lcm_eventlog_destroy(log);
	tm_frame_free(disk);
	scan_close(scan);
	printf("frames %d poses %d mosaics %d statuses %d states %s\n", frames, poses, mosaics, statuses, states);
	for (int e = 0; e < nerrors; e++)
		printf("last_error: %s\n", errors[e]);
	return bad ? 1 : 0;
}

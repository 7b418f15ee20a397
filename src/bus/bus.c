/* bus.c - LCM publishing for the daemon. The LCM instance is the main
 * thread's; nothing here is called from the worker. */
#include <errno.h>
#include <lcm/lcm.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "bus/image.h"
#include "tofmosaic/bus/bus.h"
#include "tofmosaic/common/clock.h"
#include "tofmosaic/vision/mosaic.h"
#include "tofmosaic_frame_t.h"
#include "tofmosaic_pose_t.h"
#include "tofmosaic_mosaic_t.h"
#include "tofmosaic_status_t.h"

struct bus {
	lcm_t *lcm;
	char prefix[64];
	int64_t status_seq;
	bus_recorder_fn recorder;
	void *recorder_ud;
	bool record_only;
};

/* Publishes encoded bytes on PREFIX_SUFFIX, the recorder getting the very
 * same bytes first: what the daemon sent, whether or not the network took
 * it. Takes buf. */
static int send(struct bus *b, const char *suffix, void *buf, int len)
{
	char ch[96];
	bus_channel(b, suffix, ch, sizeof(ch));
	if (b->recorder)
		b->recorder(ch, clock_utime(), buf, (size_t)len, b->recorder_ud);
	int rc = b->record_only || lcm_publish(b->lcm, ch, buf, (unsigned)len) == 0 ? 0 : -EIO;
	free(buf);
	return rc;
}

/* What lcm-gen's TYPE_publish() does, through send(): encoded once. */
#define SEND(rc, b, suffix, type, msg)                                           \
	do {                                                                     \
		int n_ = type##_encoded_size(msg);                               \
		void *buf_ = n_ > 0 ? malloc((size_t)n_) : NULL;                 \
		if (!buf_)                                                       \
			(rc) = -ENOMEM;                                          \
		else if (type##_encode(buf_, 0, n_, msg) != n_) {                \
			free(buf_);                                              \
			(rc) = -EINVAL;                                          \
		} else                                                           \
			(rc) = send(b, suffix, buf_, n_);                        \
	} while (0)

void bus_set_recorder(struct bus *b, bus_recorder_fn fn, void *ud)
{
	b->recorder = fn;
	b->recorder_ud = ud;
}

void bus_set_record_only(struct bus *b, bool on)
{
	b->record_only = on;
}

struct bus *bus_open(const char *url, const char *prefix, char *err, size_t errlen)
{
	struct bus *b = calloc(1, sizeof(*b));
	if (!b) {
		snprintf(err, errlen, "lcm: out of memory");
		errno = ENOMEM;
		return NULL;
	}
	snprintf(b->prefix, sizeof(b->prefix), "%s", prefix);
	b->lcm = lcm_create(url);
	if (!b->lcm) {
		snprintf(err, errlen, "lcm: cannot open '%s' (for udpm: is there a multicast route? "
			 "e.g. ip route add 224.0.0.0/4 dev lo)", url);
		free(b);
		errno = ENETUNREACH;
		return NULL;
	}
	return b;
}

void bus_close(struct bus *b)
{
	if (!b)
		return;
	lcm_destroy(b->lcm);
	free(b);
}

int bus_fileno(struct bus *b)
{
	return lcm_get_fileno(b->lcm);
}

int bus_dispatch(struct bus *b)
{
	return lcm_handle_timeout(b->lcm, 0) < 0 ? -EIO : 0;
}

struct _lcm_t *bus_lcm(struct bus *b)
{
	return b->lcm;
}

void bus_channel(const struct bus *b, const char *suffix, char *out, size_t len)
{
	snprintf(out, len, "%s_%s", b->prefix, suffix);
}

int bus_publish_frame(struct bus *b, const char *scan_id, int planned, const struct tm_frame *f,
		      const struct tm_intrinsics *intr, bool zlib)
{
	tofmosaic_frame_t m;
	memset(&m, 0, sizeof(m));
	m.utime = f->utime;
	m.scan_id = (char *)scan_id;
	m.index = (int32_t)f->index;
	m.planned = planned;
	m.has_angle = f->has_angle;
	m.angle_deg = f->has_angle ? f->angle_deg : 0.0;
	m.fx = intr->fx;
	m.fy = intr->fy;
	m.cx = intr->cx;
	m.cy = intr->cy;
	memcpy(m.distortion, intr->dist, sizeof(m.distortion));
	int rc = image_pack16(&m.depth, f->depth, f->width, f->height, zlib);
	if (rc == 0)
		rc = image_pack16(&m.amplitude, f->amplitude, f->width, f->height, zlib);
	if (rc == 0 && f->confidence)
		rc = image_pack16(&m.confidence, f->confidence, f->width, f->height, zlib);
	if (rc == 0)
		SEND(rc, b, "FRAME", tofmosaic_frame_t, &m);
	image_release(&m.depth);
	image_release(&m.amplitude);
	image_release(&m.confidence);
	return rc;
}

int bus_publish_status(struct bus *b, const struct bus_status *st)
{
	char *names[BUS_MAX_PARTS], *details[BUS_MAX_PARTS];
	int8_t health[BUS_MAX_PARTS];
	int n = st->nparts < BUS_MAX_PARTS ? st->nparts : BUS_MAX_PARTS;
	for (int i = 0; i < n; i++) {
		names[i] = (char *)st->parts[i].name;
		details[i] = (char *)st->parts[i].detail;
		health[i] = (int8_t)st->parts[i].health;
	}
	tofmosaic_status_t m = {
		.utime = clock_utime(),
		.seq = b->status_seq++,
		.state = (int8_t)st->state,
		.state_name = (char *)(st->state_name ? st->state_name : ""),
		.scan_id = (char *)(st->scan_id ? st->scan_id : ""),
		.scan_dir = (char *)(st->scan_dir ? st->scan_dir : ""),
		.frames_done = st->frames_done,
		.frames_planned = st->frames_planned,
		.angle_deg = st->angle_deg,
		.last_error = (char *)(st->last_error ? st->last_error : ""),
		.command_seq = st->command_seq,
		.command_reply = (char *)(st->command_reply ? st->command_reply : ""),
		.scans_completed = st->scans_completed,
		.scans_failed = st->scans_failed,
		.scans_unprocessed = st->scans_unprocessed,
		.frames_published = st->frames_published,
		.frames_dropped = st->frames_dropped,
		.commands_refused = st->commands_refused,
		.nparts = (int16_t)n,
		.part_name = names,
		.part_health = health,
		.part_detail = details,
	};
	int rc;
	SEND(rc, b, "STATUS", tofmosaic_status_t, &m);
	return rc;
}

int bus_publish_pose(struct bus *b, const struct bus_pose *p)
{
	tofmosaic_pose_t m = {
		.utime = p->utime,
		.scan_id = (char *)(p->scan_id ? p->scan_id : ""),
		.index = p->index,
		.reference_index = p->reference_index,
		.method = (int8_t)p->method,
		.flagged = p->flagged,
		.note = (char *)(p->note ? p->note : ""),
		.tiepoints = p->tiepoints,
		.inliers = p->inliers,
		.residual_rms_m = p->residual_rms_m,
		.scale = p->scale,
		.prior_deviation_deg = p->prior_dev_deg,
		.prior_deviation_m = p->prior_dev_m,
		.compute_ms = p->compute_ms,
	};
	memcpy(m.local_t, p->local.t, sizeof(m.local_t));
	memcpy(m.local_q, p->local.q, sizeof(m.local_q));
	memcpy(m.global_t, p->global.t, sizeof(m.global_t));
	memcpy(m.global_q, p->global.q, sizeof(m.global_q));
	int rc;
	SEND(rc, b, "POSE", tofmosaic_pose_t, &m);
	return rc;
}

int bus_publish_mosaic(struct bus *b, const char *scan_id, const struct mosaic *m, size_t *bytes)
{
	if (!b || !m || !m->range || !m->amplitude || m->g.width < 1 || m->g.height < 1)
		return -EINVAL;
	const struct mosaic_geom *g = &m->g;
	size_t np = (size_t)g->width * (size_t)g->height;
	uint16_t *px = malloc(np * sizeof(uint16_t));
	if (!px)
		return -ENOMEM;
	tofmosaic_mosaic_t msg;
	memset(&msg, 0, sizeof(msg));
	msg.utime = clock_utime();
	msg.scan_id = (char *)(scan_id ? scan_id : "");
	msg.frames_used = m->frames_used;
	msg.frames_total = m->nframes;
	msg.projection = (int8_t)g->projection;
	memcpy(msg.centre, g->centre, sizeof(msg.centre));
	memcpy(msg.axis, g->axis, sizeof(msg.axis));
	memcpy(msg.forward, g->forward, sizeof(msg.forward));
	msg.u0 = g->u0;
	msg.du = g->du;
	msg.v0 = g->v0;
	msg.dv = g->dv;
	msg.full_turn = g->full_turn;
	/* the same millimetres as mosaic/depth.png */
	for (size_t i = 0; i < np; i++) {
		double mm = m->range[i] * 1000.0;
		px[i] = !(m->range[i] > 0) ? 0 : mm >= 65535.0 ? 65535 : mm < 1.0 ? 1 : (uint16_t)lround(mm);
	}
	int rc = image_pack16(&msg.range, px, g->width, g->height, true);
	for (size_t i = 0; rc == 0 && i < np; i++) {
		double a = m->amplitude[i];
		px[i] = !(m->range[i] > 0) || !(a > 0) ? 0 : a >= 65535.0 ? 65535 : (uint16_t)lround(a);
	}
	if (rc == 0)
		rc = image_pack16(&msg.amplitude, px, g->width, g->height, true);
	free(px);
	if (rc == 0) {
		if (bytes)
			*bytes = (size_t)tofmosaic_mosaic_t_encoded_size(&msg);
		SEND(rc, b, "MOSAIC", tofmosaic_mosaic_t, &msg);
	}
	image_release(&msg.range);
	image_release(&msg.amplitude);
	return rc;
}

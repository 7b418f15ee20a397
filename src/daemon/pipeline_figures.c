/* pipeline_figures.c - a scan's pipeline timed (pipeline_figures.h). */
#include <string.h>

#include "daemon/pipeline_figures.h"
#include "tofmosaic/common/clock.h"
#include "tofmosaic/common/log.h"

void figures_reset(struct pipeline_figures *f)
{
	memset(f, 0, sizeof(*f));
}

void figures_last_frame(struct pipeline_figures *f)
{
	f->t_last_frame_us = clock_mono_us();
}

void figures_wait(struct pipeline_figures *f)
{
	if (!f->wait_since_us) {
		f->slot_waits++;
		f->wait_since_us = clock_mono_us();
	}
}

void figures_waited(struct pipeline_figures *f)
{
	if (f->wait_since_us) {
		f->waited_us += clock_mono_us() - f->wait_since_us;
		f->wait_since_us = 0;
	}
}

double figures_busy(struct pipeline_figures *f, int64_t from_us, int64_t to_us)
{
	double ms = (double)(to_us - from_us) / 1000.0;
	f->busy_ms += ms;
	if (f->t_last_frame_us) {
		int64_t from = from_us > f->t_last_frame_us ? from_us : f->t_last_frame_us;
		if (to_us > from)
			f->busy_after_ms += (double)(to_us - from) / 1000.0;
	}
	return ms;
}

void figures_published(struct pipeline_figures *f, double build_ms)
{
	f->published_ms = (double)(clock_mono_us() - f->t_last_frame_us) / 1000.0;
	f->busy_after_pub_ms = f->busy_after_ms;
	f->build_ms = build_ms;
}

void figures_log(const struct pipeline_figures *f, const char *scan_id, double save_ms)
{
	/* ARCHITECTURE.md, "The targets": the last frame to the mosaic published */
	double closed_ms = (double)(clock_mono_us() - f->t_last_frame_us) / 1000.0;
	log_info("scan %s: pipeline: last frame to mosaic published %.1f ms, to its files written %.1f ms; "
		 "compute after the last frame %.1f ms to the publish (last pair %.1f, loop closure %.1f, "
		 "mosaic %.1f); writing the mosaic %.1f ms; worker busy %.1f ms, "
		 "%.1f %% of it before the last frame; %d stops waited %.1f ms for a slot",
		 scan_id, f->published_ms, closed_ms, f->busy_after_pub_ms, f->last_pair_ms, f->finish_ms,
		 f->build_ms, save_ms, f->busy_ms,
		 f->busy_ms > 0 ? 100.0 * (f->busy_ms - f->busy_after_ms) / f->busy_ms : 0.0, f->slot_waits,
		 (double)f->waited_us / 1000.0);
}

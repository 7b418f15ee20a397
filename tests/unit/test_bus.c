/* test_bus.c - images on the wire and the LCM types, encoded, published
 * through memq:// and decoded again. */
#include <lcm/lcm.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>
#include <cmocka.h>

#include "tm_test.h"

#include "bus/image.h"
#include "helpers/sim_scan.h"
#include "tofmosaic/vision/mosaic.h"
#include "tofmosaic/bus/bus.h"
#include "tofmosaic_command_t.h"
#include "tofmosaic_frame_t.h"
#include "tofmosaic_mosaic_t.h"
#include "tofmosaic_pose_t.h"
#include "tofmosaic_status_t.h"

#define W 176
#define H 144

static void fill(uint16_t *px, unsigned seed)
{
	for (int i = 0; i < W * H; i++)
		px[i] = (uint16_t)((i * 2654435761u + seed) >> 7);
}

static void test_image_round_trip(void **state)
{
	uint16_t in[W * H], out[W * H];
	char err[256];
	fill(in, 1);
	for (int z = 0; z < 2; z++) {
		tofmosaic_image_t img;
		assert_int_equal(image_pack16(&img, in, W, H, z), 0);
		assert_int_equal(img.raw_size, W * H * 2);
		if (!z)
			assert_int_equal(img.size, W * H * 2);
		memset(out, 0, sizeof(out));
		assert_int_equal(image_unpack16(&img, W, H, out, err, sizeof(err)), 0);
		assert_memory_equal(in, out, sizeof(in));
		image_release(&img);
	}
}

static void test_image_zlib_shrinks_smooth_data(void **state)
{
	uint16_t in[W * H];
	for (int i = 0; i < W * H; i++)
		in[i] = (uint16_t)(1000 + i / W);
	tofmosaic_image_t img;
	assert_int_equal(image_pack16(&img, in, W, H, true), 0);
	assert_true(img.size < W * H * 2 / 10);
	image_release(&img);
}

static void test_image_refuses_lies(void **state)
{
	uint16_t in[W * H], out[W * H];
	char err[256];
	fill(in, 2);
	tofmosaic_image_t img;
	assert_int_equal(image_pack16(&img, in, W, H, true), 0);
	assert_int_equal(image_unpack16(&img, W + 1, H, out, err, sizeof(err)), -EINVAL);
	assert_non_null(strstr(err, "expected 177x144"));
	img.data[img.size / 2] ^= 0x55;   /* corrupt the stream */
	assert_int_equal(image_unpack16(&img, W, H, out, err, sizeof(err)), -EINVAL);
	assert_non_null(strstr(err, "zlib"));
	img.data[img.size / 2] ^= 0x55;
	img.size -= 10;                   /* truncated */
	assert_int_equal(image_unpack16(&img, W, H, out, err, sizeof(err)), -EINVAL);
	img.size += 10;
	img.compression = 9;
	assert_int_equal(image_unpack16(&img, W, H, out, err, sizeof(err)), -EINVAL);
	assert_non_null(strstr(err, "compression"));
	img.compression = TOFMOSAIC_IMAGE_T_COMPRESSION_ZLIB;
	img.pixel_format = TOFMOSAIC_IMAGE_T_FORMAT_GRAY8;
	assert_int_equal(image_unpack16(&img, W, H, out, err, sizeof(err)), -EINVAL);
	image_release(&img);
}

struct got {
	int frames, statuses;
	tofmosaic_frame_t *frame;
	tofmosaic_status_t *status;
};

static void on_frame(const lcm_recv_buf_t *rb, const char *ch, const tofmosaic_frame_t *m, void *ud)
{
	struct got *g = ud;
	g->frames++;
	g->frame = tofmosaic_frame_t_copy(m);
}

static void on_status(const lcm_recv_buf_t *rb, const char *ch, const tofmosaic_status_t *m, void *ud)
{
	struct got *g = ud;
	g->statuses++;
	g->status = tofmosaic_status_t_copy(m);
}

static void test_frame_and_status_through_memq(void **state)
{
	char err[256];
	struct bus *b = bus_open("memq://", "BOX7", err, sizeof(err));
	assert_non_null(b);
	struct got g = { 0 };
	tofmosaic_frame_t_subscription_t *fs = tofmosaic_frame_t_subscribe(bus_lcm(b), "BOX7_FRAME", on_frame, &g);
	tofmosaic_status_t_subscription_t *ss = tofmosaic_status_t_subscribe(bus_lcm(b), "BOX7_STATUS", on_status, &g);

	struct tm_frame *f = tm_frame_new(W, H, true);
	fill(f->depth, 3);
	fill(f->amplitude, 4);
	fill(f->confidence, 5);
	f->index = 4;
	f->utime = 1765600000123456;
	f->has_angle = true;
	f->angle_deg = 40.0;
	struct tm_intrinsics in;
	tm_intrinsics_sr4000(&in);
	assert_int_equal(bus_publish_frame(b, "20261213-101010", 8, f, &in, true), 0);

	struct bus_status st = {
		.state = 2, .state_name = "moving", .scan_id = "20261213-101010", .scan_dir = "/tmp/x",
		.frames_done = 4, .frames_planned = 8, .angle_deg = 40.0, .last_error = "",
		.command_seq = -1, .frames_published = 5, .nparts = 2,
	};
	st.parts[0] = (struct bus_part){ .name = "camera", .health = BUS_HEALTH_OK, .detail = "SR4000 SIM-1" };
	st.parts[1] = (struct bus_part){ .name = "turntable", .health = BUS_HEALTH_FAILED, .detail = "no answer" };
	assert_int_equal(bus_publish_status(b, &st), 0);
	while (lcm_handle_timeout(bus_lcm(b), 0) > 0)
		;
	assert_int_equal(g.frames, 1);
	assert_int_equal(g.statuses, 1);

	uint16_t px[W * H];
	assert_int_equal(g.frame->index, 4);
	assert_int_equal(g.frame->planned, 8);
	assert_true(g.frame->utime == f->utime);
	assert_string_equal(g.frame->scan_id, "20261213-101010");
	assert_near(g.frame->angle_deg, 40.0, 0);
	assert_near(g.frame->fx, in.fx, 0);
	assert_near(g.frame->distortion[0], in.dist[0], 0);
	assert_int_equal(image_unpack16(&g.frame->depth, W, H, px, err, sizeof(err)), 0);
	assert_memory_equal(px, f->depth, sizeof(px));
	assert_int_equal(image_unpack16(&g.frame->amplitude, W, H, px, err, sizeof(err)), 0);
	assert_memory_equal(px, f->amplitude, sizeof(px));
	assert_int_equal(image_unpack16(&g.frame->confidence, W, H, px, err, sizeof(err)), 0);
	assert_memory_equal(px, f->confidence, sizeof(px));

	assert_int_equal(g.status->state, TOFMOSAIC_STATUS_T_STATE_MOVING);
	assert_string_equal(g.status->state_name, "moving");
	assert_int_equal(g.status->frames_done, 4);
	assert_int_equal(g.status->nparts, 2);
	assert_string_equal(g.status->part_name[1], "turntable");
	assert_int_equal(g.status->part_health[1], TOFMOSAIC_STATUS_T_HEALTH_FAILED);
	assert_string_equal(g.status->part_detail[0], "SR4000 SIM-1");

	tofmosaic_frame_t_destroy(g.frame);
	tofmosaic_status_t_destroy(g.status);
	tm_frame_free(f);
	tofmosaic_frame_t_unsubscribe(bus_lcm(b), fs);
	tofmosaic_status_t_unsubscribe(bus_lcm(b), ss);
	bus_close(b);
}

/* The types the daemon does not publish yet still encode and decode: what a
 * subscriber built from lcmtypes/ will see. */
static void test_other_types_round_trip(void **state)
{
	uint8_t buf[4096];
	uint8_t mac[32];
	char sender[] = "test", proj[] = "spherical", sid[] = "s", note[] = "";
	memset(mac, 0xab, sizeof(mac));
	tofmosaic_command_t c = { .utime = 1, .seq = 9, .nonce = -5, .sender = sender,
				  .command = TOFMOSAIC_COMMAND_T_START, .stops = 24, .step_deg = 15,
				  .projection = proj, .hmac_len = 32, .hmac = mac };
	int n = tofmosaic_command_t_encode(buf, 0, sizeof(buf), &c);
	assert_true(n > 0);
	tofmosaic_command_t c2;
	assert_int_equal(tofmosaic_command_t_decode(buf, 0, n, &c2), n);
	assert_int_equal(c2.stops, 24);
	assert_string_equal(c2.projection, "spherical");
	assert_memory_equal(c2.hmac, mac, 32);
	tofmosaic_command_t_decode_cleanup(&c2);
	/* a truncated message is refused, not read past. lcm-gen 1.3.1's decode
	 * does not free what it decoded before the failure: zero the struct
	 * first, then cleanup frees exactly that (the daemon must do the same) */
	memset(&c2, 0, sizeof(c2));
	assert_true(tofmosaic_command_t_decode(buf, 0, n - 1, &c2) < 0);
	tofmosaic_command_t_decode_cleanup(&c2);

	tofmosaic_pose_t p = { .utime = 2, .scan_id = sid, .index = 3, .reference_index = 2,
			       .local_q = { 0, 0, 0, 1 }, .global_q = { 0, 0.0871557, 0, 0.9961947 },
			       .method = TOFMOSAIC_POSE_T_METHOD_DENSE, .tiepoints = 120, .inliers = 98,
			       .residual_rms_m = 0.004, .scale = 1.0002, .note = note };
	n = tofmosaic_pose_t_encode(buf, 0, sizeof(buf), &p);
	assert_true(n > 0);
	tofmosaic_pose_t p2;
	assert_int_equal(tofmosaic_pose_t_decode(buf, 0, n, &p2), n);
	assert_near(p2.global_q[1], 0.0871557, 0);
	assert_int_equal(p2.inliers, 98);
	tofmosaic_pose_t_decode_cleanup(&p2);

	uint8_t px[8] = { 1, 2, 3, 4, 5, 6, 7, 8 };
	tofmosaic_mosaic_t m = { .utime = 3, .scan_id = sid, .frames_used = 8,
				 .projection = TOFMOSAIC_MOSAIC_T_PROJECTION_CYLINDRICAL, .axis = { 0, -1, 0 },
				 .du = 0.0043, .range = { .width = 2, .height = 2, .pixel_format = 1, .raw_size = 8,
							 .size = 8, .data = px },
				 .amplitude = { .width = 2, .height = 2, .pixel_format = 1, .raw_size = 8,
						.size = 8, .data = px } };
	n = tofmosaic_mosaic_t_encode(buf, 0, sizeof(buf), &m);
	assert_true(n > 0);
	tofmosaic_mosaic_t m2;
	assert_int_equal(tofmosaic_mosaic_t_decode(buf, 0, n, &m2), n);
	assert_memory_equal(m2.range.data, px, 8);
	assert_near(m2.axis[1], -1, 0);
	tofmosaic_mosaic_t_decode_cleanup(&m2);
}

static void on_mosaic(const lcm_recv_buf_t *rb, const char *ch, const tofmosaic_mosaic_t *m, void *ud)
{
	tofmosaic_mosaic_t **out = ud;
	*out = tofmosaic_mosaic_t_copy(m);
}

/* A full turn at the camera's own pixel, published and received: under
 * 1 MB (udpm carries it fragmented), every field and pixel intact. */
static void test_mosaic_through_memq(void **state)
{
	struct sim_scan *s = sim_scan_make("room", 24, 15, NULL);
	assert_non_null(s);
	struct mosaic_params p;
	mosaic_params_default(&p);
	struct mosaic *m = NULL;
	char err[256];
	assert_int_equal(mosaic_build(&s->intr, s->in, s->n, &p, &m, err, sizeof(err)), 0);
	assert_true(m->g.full_turn);

	struct bus *b = bus_open("memq://", "BOX7", err, sizeof(err));
	assert_non_null(b);
	tofmosaic_mosaic_t *got = NULL;
	tofmosaic_mosaic_t_subscription_t *sub = tofmosaic_mosaic_t_subscribe(bus_lcm(b), "BOX7_MOSAIC", on_mosaic, &got);
	size_t bytes = 0;
	assert_int_equal(bus_publish_mosaic(b, "20261213-101010", m, &bytes), 0);
	while (lcm_handle_timeout(bus_lcm(b), 0) > 0)
		;
	assert_non_null(got);
	print_message("full turn %dx%d: %zu bytes on the bus\n", m->g.width, m->g.height, bytes);
	assert_true(bytes < 1000000);
	assert_string_equal(got->scan_id, "20261213-101010");
	assert_int_equal(got->projection, TOFMOSAIC_MOSAIC_T_PROJECTION_CYLINDRICAL);
	assert_int_equal(got->frames_used, 24);
	assert_int_equal(got->frames_total, 24);
	assert_true(got->full_turn);
	assert_near(got->du, m->g.du, 0);
	assert_near(got->forward[2], m->g.forward[2], 0);
	assert_near(got->centre[0], m->g.centre[0], 0);
	assert_int_equal(got->range.compression, TOFMOSAIC_IMAGE_T_COMPRESSION_ZLIB);
	size_t np = (size_t)m->g.width * (size_t)m->g.height;
	uint16_t *px = malloc(np * sizeof(uint16_t));
	assert_int_equal(image_unpack16(&got->range, m->g.width, m->g.height, px, err, sizeof(err)), 0);
	for (size_t i = 0; i < np; i++) {
		assert_true((px[i] != 0) == (m->range[i] > 0));
		if (px[i])
			assert_near(px[i], m->range[i] * 1000, 0.5);
	}
	assert_int_equal(image_unpack16(&got->amplitude, m->g.width, m->g.height, px, err, sizeof(err)), 0);
	free(px);
	tofmosaic_mosaic_t_destroy(got);
	tofmosaic_mosaic_t_unsubscribe(bus_lcm(b), sub);
	bus_close(b);
	mosaic_free(m);
	sim_scan_free(s);
}

int main(void)
{
	const struct CMUnitTest tests[] = {
		cmocka_unit_test(test_image_round_trip),
		cmocka_unit_test(test_image_zlib_shrinks_smooth_data),
		cmocka_unit_test(test_image_refuses_lies),
		cmocka_unit_test(test_frame_and_status_through_memq),
		cmocka_unit_test(test_other_types_round_trip),
		cmocka_unit_test(test_mosaic_through_memq),
	};
	return cmocka_run_group_tests(tests, NULL, NULL);
}

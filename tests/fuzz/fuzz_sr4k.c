/* fuzz_sr4k.c - what the SR4000 backend makes of the image list and the
 * images libmesasr hands it, on arbitrary bytes: the entries' types, data
 * types, sizes and pointers, the pixels and the coordinates. Beyond not
 * crashing (and never reading an image of another size than asked for), it
 * checks the frame's promises: no depth where the amplitude says
 * saturated, no confidence without depth, depth only where z is a reading.
 *
 * Input: byte 0 = width (1..32), byte 1 = height (1..32), byte 2 = entries
 * (0..4), then per entry 4 bytes (image type, data type, width, height;
 * the data is the rest of the input where it is large enough, else NULL),
 * then the pixels: distance, amplitude, confidence (uint16) and z (float),
 * short inputs padded with zeros. Includes sr4k.c to reach its statics (its
 * one global, cam_sr4k_ops, is then defined here). */
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "camera/sr4k.c"

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
	if (size < 3)
		return 0;
	int w = 1 + data[0] % 32, h = 1 + data[1] % 32, n = data[2] % 5;
	size_t npx = (size_t)w * (size_t)h, off = 3;
	size_t px_bytes = npx * (3 * sizeof(uint16_t) + sizeof(float));
	struct sr_img_entry list[4];
	memset(list, 0, sizeof(list));
	uint8_t *px = calloc(1, px_bytes);
	uint16_t *out = calloc(3 * npx, sizeof(uint16_t));
	if (!px || !out)
		goto done;
	for (int i = 0; i < n && off + 4 <= size; i++, off += 4) {
		list[i].img_type = data[off] % 10;
		list[i].data_type = data[off + 1] % 9;
		/* mostly the right size, sometimes not */
		list[i].width = (unsigned short)(data[off + 2] & 1 ? w : data[off + 2]);
		list[i].height = (unsigned short)(data[off + 3] & 1 ? h : data[off + 3]);
		list[i].data = px + (size_t)(i % 3) * npx * sizeof(uint16_t);
	}
	if (off < size)
		memcpy(px, data + off, size - off < px_bytes ? size - off : px_bytes);
	const uint16_t *dist = sr4k_image(list, n, SR_IT_DISTANCE, w, h);
	const uint16_t *amp = sr4k_image(list, n, SR_IT_AMPLITUDE, w, h);
	const uint16_t *conf = sr4k_image(list, n, SR_IT_CONF_MAP, w, h);
	/* a returned image is one of the entries of exactly that size */
	for (int k = 0; k < 3; k++) {
		const uint16_t *img = k == 0 ? dist : k == 1 ? amp : conf;
		if (!img)
			continue;
		int found = 0;
		for (int i = 0; i < n; i++)
			found |= list[i].data == img && list[i].width == w && list[i].height == h &&
				 list[i].data_type == SR_DT_USHORT;
		if (!found)
			abort();
	}
	if (!dist || !amp)
		goto done;
	float *z = (float *)(px + 3 * npx * sizeof(uint16_t));
	struct tm_frame f = { .width = w, .height = h, .depth = out, .amplitude = out + npx, .confidence = out + 2 * npx };
	struct sr4k_images im = { .distance = dist, .amplitude = amp, .confidence = conf, .z = z };
	int valid = sr4k_convert(&im, w, h, &f), seen = 0;
	for (size_t i = 0; i < npx; i++) {
		if (f.depth[i]) {
			seen++;
			if ((amp[i] & TM_AMP_SATURATED) || dist[i] == 0 || !(z[i] >= TM_MIN_DEPTH_M))
				abort();
		} else if (f.confidence[i]) {
			abort();
		}
		if (f.amplitude[i] != amp[i])
			abort();
	}
	if (seen != valid)
		abort();
done:
	free(px);
	free(out);
	return 0;
}

/* fuzz_status.c - status_decode on arbitrary bytes, as the client runs it
 * on every packet of PREFIX_STATUS (anyone on the LAN may send one).
 * Beyond not crashing: a status that decodes encodes back to exactly the
 * bytes it came from, and a refusal says why. */
#include <errno.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "tofmosaic/bus/status_wire.h"

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
	tofmosaic_status_t m;
	char why[256] = "";
	int rc = status_decode(data, size, &m, why, sizeof(why));
	if (rc < 0) {
		if (rc != -EPROTO || !why[0])
			abort();
		return 0;
	}
	int n = tofmosaic_status_t_encoded_size(&m);
	uint8_t *back = malloc((size_t)n);
	if (!back || n != (int)size || tofmosaic_status_t_encode(back, 0, n, &m) != n || memcmp(back, data, size) != 0)
		abort();
	free(back);
	tofmosaic_status_t_decode_cleanup(&m);
	return 0;
}

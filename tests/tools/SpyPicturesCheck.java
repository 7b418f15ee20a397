// SpyPicturesCheck - the lcm-spy views' decoding of image_t
// (tools/spy/tofmosaic/spy/Pictures.java) on good and bad images, for
// tests/system/spy_xvfb.sh: a view shows what a message says or says why it
// cannot, and never throws on what comes off the network.
//
//   java -cp TYPES:VIEWS:LCM:. SpyPicturesCheck
import java.io.ByteArrayOutputStream;
import java.util.Random;
import java.util.zip.Deflater;

import tofmosaic.image_t;
import tofmosaic.spy.Pictures;

public class SpyPicturesCheck {
	static int failures;

	static image_t image(int w, int h, byte compression, byte[] data, int raw) {
		image_t im = new image_t();
		im.width = w;
		im.height = h;
		im.pixel_format = image_t.FORMAT_GRAY16;
		im.compression = compression;
		im.raw_size = raw;
		im.size = data.length;
		im.data = data;
		return im;
	}

	static byte[] zlib(byte[] raw) {
		Deflater d = new Deflater();
		d.setInput(raw);
		d.finish();
		ByteArrayOutputStream o = new ByteArrayOutputStream();
		byte[] b = new byte[4096];
		while (!d.finished())
			o.write(b, 0, d.deflate(b));
		d.end();
		return o.toByteArray();
	}

	static void bad(String what, image_t im) {
		try {
			Pictures.gray16(im);
			System.out.println("FAIL: " + what + ": decoded");
			failures++;
		} catch (Pictures.BadImage e) {
			System.out.println("ok: " + what + ": " + e.getMessage());
		} catch (RuntimeException e) {
			System.out.println("FAIL: " + what + ": threw " + e);
			failures++;
		}
	}

	public static void main(String[] args) throws Exception {
		int w = 176, h = 144, n = w * h;
		byte[] raw = new byte[2 * n];
		for (int i = 0; i < n; i++) {
			raw[2 * i] = (byte)(i * 7);
			raw[2 * i + 1] = (byte)(i >> 5);
		}
		byte[] z = zlib(raw);
		for (byte c : new byte[] { image_t.COMPRESSION_NONE, image_t.COMPRESSION_ZLIB }) {
			int[] px = Pictures.gray16(image(w, h, c, c == 0 ? raw : z, 2 * n));
			for (int i = 0; i < n; i++)
				if (px[i] != ((raw[2 * i] & 255) | (raw[2 * i + 1] & 255) << 8)) {
					System.out.println("FAIL: compression " + c + ": pixel " + i + " is " + px[i]);
					failures++;
					break;
				}
		}
		System.out.println("ok: GRAY16 decoded, raw and zlib, little-endian");
		if (Pictures.gray16(image(0, 0, image_t.COMPRESSION_NONE, new byte[0], 0)) != null) {
			System.out.println("FAIL: an empty image is not null");
			failures++;
		}
		bad("raw_size not the pixels'", image(w, h, image_t.COMPRESSION_NONE, raw, 2 * n - 2));
		bad("data shorter than the pixels", image(w, h, image_t.COMPRESSION_NONE, new byte[10], 2 * n));
		bad("zlib cut short", image(w, h, image_t.COMPRESSION_ZLIB, java.util.Arrays.copyOf(z, z.length / 2), 2 * n));
		bad("zlib of too few pixels", image(w, h + 1, image_t.COMPRESSION_ZLIB, z, 2 * n + 2 * w));
		bad("not zlib", image(w, h, image_t.COMPRESSION_ZLIB, new byte[] { 1, 2, 3, 4 }, 2 * n));
		bad("an unknown compression", image(w, h, (byte)9, raw, 2 * n));
		bad("a negative width", image(-4, h, image_t.COMPRESSION_NONE, raw, 2 * n));
		bad("2^31 pixels", image(1 << 16, 1 << 15, image_t.COMPRESSION_NONE, raw, 0));
		image_t f = image(w, h, image_t.COMPRESSION_NONE, raw, 2 * n);
		f.pixel_format = image_t.FORMAT_FLOAT32;
		bad("FLOAT32 pixels", f);
		// random bytes as zlib data, and random headers: a BadImage or pixels, never an exception
		Random r = new Random(1);
		for (int k = 0; k < 2000; k++) {
			byte[] d = new byte[r.nextInt(64)];
			r.nextBytes(d);
			image_t im = image(r.nextInt(40) - 2, r.nextInt(40) - 2, (byte)r.nextInt(3), d, r.nextInt(3000) - 4);
			try {
				Pictures.gray16(im);
			} catch (Pictures.BadImage e) {
				// said why
			} catch (RuntimeException e) {
				System.out.println("FAIL: random image " + k + ": threw " + e);
				failures++;
				break;
			}
		}
		System.out.println("ok: 2000 random images: decoded or refused with a reason");
		// lcm-java reads the UTF-8 of "°" (c2 b0) as two chars
		if (Pictures.text("axis known to 0.349\u00c2\u00b0").equals("axis known to 0.349\u00b0")) {
			System.out.println("ok: strings read back as the daemon's UTF-8");
		} else {
			System.out.println("FAIL: UTF-8 strings");
			failures++;
		}
		System.exit(failures == 0 ? 0 : 1);
	}
}

// SpyViewsCheck - the lcm-spy views (tools/spy/tofmosaic/spy/) on good and
// bad messages, headless, for tests/system/spy_xvfb.sh: image_t decoding
// on good, bad and damaged images, and each view fed malformed frame_t,
// mosaic_t and status_t. A view shows what a message says or says why it
// cannot, and never throws on what comes off the network.
//
//   java -Djava.awt.headless=true -cp TYPES:VIEWS:LCM:. tofmosaic.spy.SpyViewsCheck
//
// In the views' package, to reach what lcm-spy reaches: create(channel)
// and each message's prepare(...).
package tofmosaic.spy;

import java.io.ByteArrayOutputStream;
import java.util.Random;
import java.util.zip.Deflater;
import javax.swing.JComponent;
import javax.swing.JLabel;

import lcm.spy.ChannelData;
import tofmosaic.frame_t;
import tofmosaic.image_t;
import tofmosaic.mosaic_t;
import tofmosaic.status_t;

public class SpyViewsCheck {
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

	static String text(JComponent body, String name) {
		java.util.List<JComponent> all = new java.util.ArrayList<>();
		all.add(body);
		for (int i = 0; i < all.size(); i++)
			for (java.awt.Component c : all.get(i).getComponents())
				if (c instanceof JComponent)
					all.add((JComponent)c);
		for (JComponent c : all)
			if (name.equals(c.getName()) && c instanceof JLabel)
				return ((JLabel)c).getText();
		return null;
	}

	/** msg put on a new view of v; what its label named caption says. */
	static String put(View v, Object msg, String caption) {
		ChannelData cd = new ChannelData();
		cd.name = "CHECK";
		View.Shown s = v.create(cd);
		try {
			s.prepare(msg).run();
		} catch (RuntimeException e) {
			return "threw " + e;
		}
		return text(s.body(), caption);
	}

	static void expect(String what, String got, String want) {
		if (got != null && got.contains(want)) {
			System.out.println("ok: " + what + ": " + got);
		} else {
			System.out.println("FAIL: " + what + ": '" + got + "', wanted '" + want + "'");
			failures++;
		}
	}

	/** Each view fed good and malformed messages. */
	static void views(byte[] raw, byte[] z, int w, int h) {
		frame_t f = new frame_t();
		f.scan_id = "20261225-000000";
		f.index = 2;
		f.planned = 8;
		f.depth = image(w, h, image_t.COMPRESSION_ZLIB, z, raw.length);
		f.amplitude = image(w, h, image_t.COMPRESSION_NONE, raw, raw.length);
		f.confidence = image(0, 0, image_t.COMPRESSION_NONE, new byte[0], 0);
		String cap = "tofmosaic.frame.caption";
		expect("a frame without confidence", put(new FrameView(), f, cap), "frame 2 (stop 3 of 8)");
		f.amplitude = image(w, h - 1, image_t.COMPRESSION_NONE, java.util.Arrays.copyOf(raw, raw.length - 2 * w),
				    raw.length - 2 * w);
		expect("a frame whose amplitude is not the depth's size", put(new FrameView(), f, cap), "cannot show it");
		f.depth = image(0, 0, image_t.COMPRESSION_NONE, new byte[0], 0);
		expect("a frame without depth", put(new FrameView(), f, cap), "cannot show it: no depth image");
		f.depth = image(w, h, image_t.COMPRESSION_ZLIB, new byte[] { 7 }, raw.length);
		expect("a frame with broken zlib", put(new FrameView(), f, cap), "cannot show it: zlib");

		mosaic_t m = new mosaic_t();
		m.scan_id = "20261225-000000";
		m.frames_used = m.frames_total = 8;
		m.projection = 42;
		m.range = image(w, h, image_t.COMPRESSION_ZLIB, z, raw.length);
		m.amplitude = image(w, h, image_t.COMPRESSION_NONE, raw, raw.length);
		cap = "tofmosaic.mosaic.caption";
		expect("a mosaic of an unknown projection", put(new MosaicView(), m, cap), "projection 42");
		m.amplitude = image(1, 1, image_t.COMPRESSION_NONE, new byte[2], 2);
		expect("a mosaic whose amplitude is not the range's size", put(new MosaicView(), m, cap), "cannot show it");
		m.range = image(100000, 100000, image_t.COMPRESSION_NONE, new byte[0], 0);
		expect("a mosaic of 10^10 pixels", put(new MosaicView(), m, cap), "cannot show it: size");

		status_t st = new status_t();
		st.state = 99;
		st.state_name = "st\u00c3\u00a4te";   // what lcm-java makes of UTF-8 "stäte"
		st.scan_id = st.scan_dir = st.last_error = st.command_reply = "";
		st.nparts = 0;
		st.part_name = st.part_detail = new String[0];
		st.part_health = new byte[0];
		expect("a status of no parts and an unknown state", put(new StatusView(), st, "tofmosaic.status.state"), "st\u00e4te");
		st.nparts = 1;
		st.part_name = new String[] { "camera" };
		st.part_detail = new String[] { "gone" };
		st.part_health = new byte[] { 17 };
		st.frames_planned = 0;
		st.frames_done = 5;
		expect("a part of an unknown health", put(new StatusView(), st, "tofmosaic.status.stop"), "stop 5 of 0");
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
		// damaged images: consistent headers, zlib of random pixels with
		// random bytes changed, cut or grown; a BadImage or pixels, never
		// an exception
		Random r = new Random(1);
		int decoded = 0, refused = 0;
		for (int k = 0; k < 2000; k++) {
			int iw = 1 + r.nextInt(40), ih = 1 + r.nextInt(40);
			byte[] px = new byte[2 * iw * ih];
			r.nextBytes(px);
			byte[] d = zlib(px);
			for (int j = r.nextInt(4); j > 0; j--)
				d[r.nextInt(d.length)] = (byte)r.nextInt(256);
			if (r.nextInt(4) == 0)
				d = java.util.Arrays.copyOf(d, r.nextInt(d.length + 8));
			try {
				Pictures.gray16(image(iw, ih, image_t.COMPRESSION_ZLIB, d, 2 * iw * ih));
				decoded++;
			} catch (Pictures.BadImage e) {
				refused++;
			} catch (RuntimeException e) {
				System.out.println("FAIL: damaged image " + k + ": threw " + e);
				failures++;
				break;
			}
		}
		if (refused < 500) {
			System.out.println("FAIL: only " + refused + " of 2000 damaged images were refused");
			failures++;
		}
		System.out.println("ok: 2000 damaged zlib images: " + decoded + " decoded, " + refused + " refused with a reason");

		views(raw, z, w, h);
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

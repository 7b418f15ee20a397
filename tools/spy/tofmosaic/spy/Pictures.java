// Pictures - what the tofmosaic views of lcm-spy draw with: image_t decoded
// to pixels, and depth turned into colour the way the scan's
// mosaic/preview.png does it (src/store/mosaic_preview.cpp): OpenCV's turbo
// colour map (the table itself is written at build time by turbo_lut.cpp,
// from OpenCV, so that the two cannot drift), red near and blue far, over
// the 1st to 99th percentile of the valid values widened to whole ticks; no
// data is one grey.
package tofmosaic.spy;

import java.awt.Color;
import java.awt.image.BufferedImage;
import java.io.DataInputStream;
import java.io.IOException;
import java.io.InputStream;
import java.nio.charset.StandardCharsets;
import java.util.function.IntPredicate;
import java.util.function.IntUnaryOperator;
import java.util.zip.DataFormatException;
import java.util.zip.Inflater;

import tofmosaic.image_t;

public final class Pictures {
	private Pictures() {}

	/** The colour of no data, preview.png's kEmpty. */
	public static final Color NO_DATA = new Color(70, 70, 70);
	/** Behind the pictures, preview.png's kBackground. */
	public static final Color BACKGROUND = new Color(34, 34, 34);
	public static final Color TEXT = new Color(235, 235, 235);
	/** Amplitude pixels the camera flags as saturated (bit 15). */
	public static final Color SATURATED = new Color(255, 0, 255);

	/** The largest image a view draws: the daemon's largest mosaic, 4096 x 4096. */
	public static final long MAX_PIXELS = 4096L * 4096L;

	private static int[] turbo;

	/** RGB of the colour map's 256 entries, index 0 far (blue), 255 near (red). */
	public static synchronized int[] turbo() {
		if (turbo != null)
			return turbo;
		try (InputStream in = Pictures.class.getResourceAsStream("turbo.lut")) {
			if (in == null)
				throw new IllegalStateException("turbo.lut is not in the plugin's jar");
			byte[] b = new byte[768];
			new DataInputStream(in).readFully(b);
			int[] t = new int[256];
			for (int k = 0; k < 256; k++)
				t[k] = (b[3 * k] & 255) << 16 | (b[3 * k + 1] & 255) << 8 | (b[3 * k + 2] & 255);
			turbo = t;
			return t;
		} catch (IOException e) {
			throw new IllegalStateException("turbo.lut: " + e);
		}
	}

	/**
	 * s as the daemon meant it: lcm-gen's Java decodes a string's bytes one
	 * char each (ISO-8859-1), and the daemon sends UTF-8 ("0.35\u00b0").
	 */
	public static String text(String s) {
		return s == null ? "" : new String(s.getBytes(StandardCharsets.ISO_8859_1), StandardCharsets.UTF_8);
	}

	/** The share of px that holds a value (non-zero), in %. */
	public static double percentValid(int[] px) {
		long n = 0;
		for (int p : px)
			if (p > 0)
				n++;
		return px.length == 0 ? 0 : 100.0 * n / px.length;
	}

	/** A GRAY16 image's pixels, row-major; null for an empty image (width 0). */
	public static int[] gray16(image_t im) throws BadImage {
		if (im == null || im.width == 0 || im.height == 0)
			return null;
		if (im.width < 0 || im.height < 0 || (long)im.width * im.height > MAX_PIXELS)
			throw new BadImage("size " + im.width + " x " + im.height + " (at most " + MAX_PIXELS + " pixels)");
		if (im.pixel_format != image_t.FORMAT_GRAY16)
			throw new BadImage("pixel format " + im.pixel_format + ", not GRAY16");
		int n = im.width * im.height;
		if (im.raw_size != 2 * n)
			throw new BadImage("raw_size " + im.raw_size + " for " + n + " 16-bit pixels");
		byte[] raw;
		if (im.compression == image_t.COMPRESSION_NONE) {
			if (im.size != 2 * n)
				throw new BadImage("size " + im.size + " uncompressed for " + n + " pixels");
			raw = im.data;
		} else if (im.compression == image_t.COMPRESSION_ZLIB) {
			Inflater z = new Inflater();
			try {
				z.setInput(im.data, 0, im.size);
				raw = new byte[2 * n];
				int got = 0;
				while (got < raw.length && !z.finished()) {
					int k = z.inflate(raw, got, raw.length - got);
					if (k == 0 && (z.needsInput() || z.needsDictionary()))
						break;
					got += k;
				}
				if (got != raw.length || !z.finished())
					throw new BadImage("zlib data gives " + got + " of " + raw.length + " bytes");
			} catch (DataFormatException e) {
				throw new BadImage("zlib: " + e.getMessage());
			} finally {
				z.end();
			}
		} else {
			throw new BadImage("compression " + im.compression);
		}
		int[] px = new int[n];
		for (int i = 0; i < n; i++)
			px[i] = (raw[2 * i] & 255) | (raw[2 * i + 1] & 255) << 8;
		return px;
	}

	public static final class BadImage extends Exception {
		BadImage(String why) { super(why); }
	}

	/** preview.png's scale: lo, hi and the tick step, in the values' unit / 1000 (mm → m). */
	public static final class Scale {
		public final double lo, hi, step;
		Scale(double lo, double hi, double step) { this.lo = lo; this.hi = hi; this.step = step; }

		/** The colour map's RGB at value v (same unit as lo, hi). */
		public int rgb(double v) {
			double t = (v - lo) / (hi - lo);
			int k = (int)Math.round(255.0 * (1.0 - Math.min(1.0, Math.max(0.0, t))));
			return turbo()[k];
		}

		/** The colour at fraction t of the bar, 0 = lo (near). */
		public int rgbAt(double t) { return rgb(lo + t * (hi - lo)); }

		public String label(double v) {
			return String.format(step < 0.1 ? "%.2f m" : step < 1 ? "%.1f m" : "%.0f m", v);
		}
	}

	/**
	 * How many pixels i (of n) where keep(i) have each 16-bit value of(i): the
	 * percentiles below come from it, in one pass and without sorting (a
	 * mosaic is up to 16 M pixels).
	 */
	static int[] histogram(int n, IntPredicate keep, IntUnaryOperator of) {
		int[] h = new int[65536];
		for (int i = 0; i < n; i++)
			if (keep.test(i))
				h[of.applyAsInt(i) & 0xffff]++;
		return h;
	}

	/** The k-th smallest (from 0) of the values counted in h. */
	static int kth(int[] h, long k) {
		for (int v = 0; v < h.length; v++)
			if ((k -= h[v]) < 0)
				return v;
		return h.length - 1;
	}

	/** preview.png's 1st and 99th percentile of the values counted in h; null when there are none. */
	static int[] percentiles(int[] h) {
		long n = 0;
		for (int c : h)
			n += c;
		if (n == 0)
			return null;
		return new int[] { kth(h, n / 100), kth(h, n - 1 - n / 100) };
	}

	private static double niceStep(double span) {
		double raw = span / 6.0;
		double p = Math.pow(10.0, Math.floor(Math.log10(raw)));
		for (double m : new double[] { 1, 2, 5, 10 })
			if (m * p >= raw)
				return m * p;
		return 10 * p;
	}

	/**
	 * The colour scale of the valid (non-zero) mm values of px, in metres:
	 * preview.png's, from the same whole millimetres (mosaic_preview.cpp).
	 */
	public static Scale depthScale(int[] px) {
		double lo = 0.5, hi = 5.0;
		int[] p = percentiles(histogram(px.length, i -> px[i] > 0, i -> px[i]));
		if (p != null) {
			lo = p[0] / 1000.0;
			hi = p[1] / 1000.0;
		}
		if (!(hi > lo + 0.05))
			hi = lo + 0.1;
		double step = niceStep(hi - lo);
		// out to whole ticks; a percentile on a tick is that tick
		return new Scale(Math.floor(lo / step + 1e-9) * step, Math.ceil(hi / step - 1e-9) * step, step);
	}

	/**
	 * Depth (mm) as colours; with amp (same size, or null) each valid pixel's
	 * colour is shaded by its amplitude as preview.png shades the mosaic: by
	 * 0.7 to 1 over the amplitude's 1st to 99th percentile where range is valid.
	 */
	public static BufferedImage depth(int[] mm, int[] amp, int w, int h, Scale s) {
		BufferedImage img = new BufferedImage(w, h, BufferedImage.TYPE_INT_RGB);
		double alo = 0, ahi = 1;
		if (amp != null) {
			int[] p = percentiles(histogram(mm.length, i -> mm[i] > 0, i -> amp[i]));
			if (p != null) {
				alo = p[0];
				ahi = p[1];
			}
		}
		boolean shade = amp != null && ahi > alo;
		for (int i = 0; i < w * h; i++) {
			int c;
			if (mm[i] == 0) {
				c = NO_DATA.getRGB() & 0xffffff;
			} else {
				c = s.rgb(mm[i] * 1e-3);
				if (shade) {
					double f = 0.7 + 0.3 * Math.min(1.0, Math.max(0.0, (amp[i] - alo) / (ahi - alo)));
					c = (int)Math.round((c >> 16 & 255) * f) << 16 | (int)Math.round((c >> 8 & 255) * f) << 8
					    | (int)Math.round((c & 255) * f);
				}
			}
			img.setRGB(i % w, i / w, c);
		}
		return img;
	}

	/**
	 * A grey picture of px stretched over [lo, hi] (black to white); pixels
	 * with any bit of flag set take flagColour instead (after the bits of
	 * mask are kept).
	 */
	public static BufferedImage grey(int[] px, int w, int h, int mask, double lo, double hi, int flag,
					 Color flagColour) {
		BufferedImage img = new BufferedImage(w, h, BufferedImage.TYPE_INT_RGB);
		double span = hi > lo ? hi - lo : 1;
		for (int i = 0; i < w * h; i++) {
			int c;
			if ((px[i] & flag) != 0) {
				c = flagColour.getRGB() & 0xffffff;
			} else {
				int g = (int)Math.round(255 * Math.min(1.0, Math.max(0.0, ((px[i] & mask) - lo) / span)));
				c = g << 16 | g << 8 | g;
			}
			img.setRGB(i % w, i / w, c);
		}
		return img;
	}

	/** The 1st and 99th percentile of (px & mask) over the pixels without flag bits. */
	public static double[] stretch(int[] px, int mask, int flag) {
		int[] p = percentiles(histogram(px.length, i -> (px[i] & flag) == 0, i -> px[i] & mask));
		return p == null ? new double[] { 0, 1 } : new double[] { p[0], p[1] };
	}
}

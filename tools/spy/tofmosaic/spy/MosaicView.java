// MosaicView - mosaic_t in lcm-spy as the scan's mosaic/preview.png draws
// it: the range colour-mapped over its 1st to 99th percentile widened to
// whole ticks, each pixel lightly shaded by the fused amplitude, enlarged
// by the preview's whole-number scale, with the colour bar below.
package tofmosaic.spy;

import java.awt.BorderLayout;
import java.awt.image.BufferedImage;
import javax.swing.BorderFactory;
import javax.swing.JComponent;
import javax.swing.JLabel;
import javax.swing.JPanel;
import javax.swing.JScrollPane;

import lcm.spy.ChannelData;
import lcm.spy.SpyPlugin;
import tofmosaic.mosaic_t;

public class MosaicView extends View implements SpyPlugin {
	@Override
	long fingerprint() {
		return mosaic_t.LCM_FINGERPRINT;
	}

	@Override
	String name() {
		return "Mosaic preview (tofmosaic)";
	}

	/** preview.png's enlargement: about 1000 pixels wide, 1 to 4, at most 1400 high. */
	static int previewScale(int w, int h) {
		int s = Math.max(1, Math.min(4, (int)Math.round(1000.0 / w)));
		while (s > 1 && h * s > 1400)
			s--;
		return s;
	}

	private static String projection(byte p) {
		switch (p) {
		case mosaic_t.PROJECTION_CYLINDRICAL: return "cylindrical";
		case mosaic_t.PROJECTION_SPHERICAL: return "spherical";
		case mosaic_t.PROJECTION_PLANAR: return "planar";
		default: return "projection " + p;
		}
	}

	@Override
	Shown create(ChannelData channel) {
		return new Shown() {
			final Widgets.Picture range = new Widgets.Picture("tofmosaic.mosaic.range", "waiting for a mosaic");
			final Widgets.ColourBar bar = new Widgets.ColourBar("tofmosaic.mosaic.scale",
									 "range from the mosaic centre (brightness: amplitude)");
			final JLabel caption = Widgets.label("tofmosaic.mosaic.caption", "waiting for a mosaic on " + channel.name);
			final JPanel body = new JPanel(new BorderLayout());
			{
				JPanel p = new JPanel(new BorderLayout());
				p.add(range, BorderLayout.CENTER);
				p.add(bar, BorderLayout.SOUTH);
				caption.setBorder(BorderFactory.createEmptyBorder(4, 6, 4, 6));
				body.add(caption, BorderLayout.NORTH);
				JScrollPane sp = new JScrollPane(p);
				sp.setBorder(null);
				body.add(sp, BorderLayout.CENTER);
			}

			@Override
			public JComponent body() {
				return body;
			}

			@Override
			public void failed(Object o, String why) {
				caption.setText("mosaic of scan " + Pictures.text(((mosaic_t)o).scan_id) + ": cannot show it: " + why);
			}

			@Override
			public Runnable prepare(Object o) {
				mosaic_t m = (mosaic_t)o;
				int w = m.range.width, h = m.range.height;
				int[] r, a;
				try {
					r = Pictures.gray16(m.range);
					a = Pictures.gray16(m.amplitude);
					if (r == null)
						throw new Pictures.BadImage("no range image");
					if (a != null && (m.amplitude.width != w || m.amplitude.height != h))
						throw new Pictures.BadImage("amplitude is not the range's size");
				} catch (Pictures.BadImage e) {
					return () -> failed(o, e.getMessage());
				}
				Pictures.Scale s = Pictures.depthScale(r);
				BufferedImage img = Pictures.depth(r, a, w, h, s);
				String ct = String.format("scan %s: %d of %d frames, %s%s, %d x %d, range on %.1f %% of the pixels",
							  Pictures.text(m.scan_id), m.frames_used, m.frames_total, projection(m.projection),
							  m.full_turn ? ", full turn" : "", w, h, Pictures.percentValid(r));
				return () -> {
					range.show(img, previewScale(w, h));
					bar.show(s);
					caption.setText(ct);
				};
			}
		};
	}
}

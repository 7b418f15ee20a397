// FrameView - a live view of frame_t in lcm-spy: the depth colour-mapped
// with its scale (as the scan's mosaic/preview.png colours the mosaic), the
// amplitude (grey, saturated pixels magenta) and the confidence (grey,
// white = best), with the frame's stop, angle and how much of it has depth.
package tofmosaic.spy;

import java.awt.BorderLayout;
import java.awt.GridBagConstraints;
import java.awt.GridBagLayout;
import java.awt.Insets;
import java.awt.image.BufferedImage;
import javax.swing.BorderFactory;
import javax.swing.JComponent;
import javax.swing.JLabel;
import javax.swing.JPanel;

import lcm.spy.ChannelData;
import lcm.spy.SpyPlugin;
import tofmosaic.frame_t;

public class FrameView extends View implements SpyPlugin {
	@Override
	long fingerprint() {
		return frame_t.LCM_FINGERPRINT;
	}

	@Override
	String name() {
		return "Depth, amplitude, confidence (tofmosaic)";
	}

	@Override
	Shown create(ChannelData channel) {
		return new Shown() {
			final Widgets.Picture depth = new Widgets.Picture("tofmosaic.frame.depth", "waiting for a frame");
			final Widgets.Picture amplitude = new Widgets.Picture("tofmosaic.frame.amplitude", "");
			final Widgets.Picture confidence = new Widgets.Picture("tofmosaic.frame.confidence", "");
			final Widgets.ColourBar bar = new Widgets.ColourBar("tofmosaic.frame.scale",
									 "depth along the optical axis");
			final JLabel caption = Widgets.label("tofmosaic.frame.caption", "waiting for a frame on " + channel.name);
			final JLabel ampCaption = Widgets.label("tofmosaic.frame.amplitude.caption", "amplitude");
			final JLabel confCaption = Widgets.label("tofmosaic.frame.confidence.caption", "confidence");
			final JLabel count = Widgets.label("tofmosaic.frame.count", " ");
			final JPanel body = new JPanel(new BorderLayout());
			{
				JPanel grid = new JPanel(new GridBagLayout());
				GridBagConstraints c = new GridBagConstraints();
				c.insets = new Insets(4, 4, 4, 4);
				c.anchor = GridBagConstraints.NORTHWEST;
				c.gridx = 0;
				c.gridy = 0;
				c.gridheight = 4;
				JPanel left = new JPanel(new BorderLayout());
				left.add(depth, BorderLayout.CENTER);
				left.add(bar, BorderLayout.SOUTH);
				grid.add(left, c);
				c.gridx = 1;
				c.gridheight = 1;
				grid.add(ampCaption, c);
				c.gridy = 1;
				grid.add(amplitude, c);
				c.gridy = 2;
				grid.add(confCaption, c);
				c.gridy = 3;
				grid.add(confidence, c);
				caption.setBorder(BorderFactory.createEmptyBorder(4, 6, 4, 6));
				count.setBorder(BorderFactory.createEmptyBorder(2, 6, 4, 6));
				body.add(caption, BorderLayout.NORTH);
				body.add(grid, BorderLayout.CENTER);
				body.add(count, BorderLayout.SOUTH);
			}

			@Override
			public JComponent body() {
				return body;
			}

			int shown;

			@Override
			public void failed(Object o, String why) {
				frame_t f = (frame_t)o;
				caption.setText("frame " + f.index + " of scan " + Pictures.text(f.scan_id) + ": cannot show it: " + why);
			}

			@Override
			public Runnable prepare(Object o) {
				frame_t f = (frame_t)o;
				int w = f.depth.width, h = f.depth.height;
				int[] d, a, k;
				try {
					d = Pictures.gray16(f.depth);
					a = Pictures.gray16(f.amplitude);
					k = Pictures.gray16(f.confidence);
					if (d == null)
						throw new Pictures.BadImage("no depth image");
					if (a != null && (f.amplitude.width != w || f.amplitude.height != h))
						throw new Pictures.BadImage("amplitude is not the depth's size");
					if (k != null && (f.confidence.width != w || f.confidence.height != h))
						throw new Pictures.BadImage("confidence is not the depth's size");
				} catch (Pictures.BadImage e) {
					return () -> failed(o, e.getMessage());
				}
				Pictures.Scale s = Pictures.depthScale(d);
				int big = Math.max(1, Math.round(528f / w)), small = Math.max(1, big * 2 / 3);
				BufferedImage di = Pictures.depth(d, null, w, h, s);
				BufferedImage ai = null, ki = null;
				String at = "no amplitude", kt = "no confidence from this camera";
				if (a != null) {
					double[] r = Pictures.stretch(a, 0x7fff, 0x8000);
					int sat = 0;
					for (int p : a)
						if ((p & 0x8000) != 0)
							sat++;
					ai = Pictures.grey(a, w, h, 0x7fff, r[0], r[1], 0x8000, Pictures.SATURATED);
					at = String.format("amplitude (%d saturated, magenta)", sat);
				}
				if (k != null) {
					ki = Pictures.grey(k, w, h, 0xffff, 0, 65535, 0, null);
					kt = "confidence (white = best)";
				}
				String ct = String.format("scan %s, frame %d (stop %d of %d)%s, %d x %d, depth on %.1f %% of the pixels",
							  Pictures.text(f.scan_id), f.index, f.index + 1, f.planned,
							  f.has_angle ? String.format(", %.2f\u00b0", f.angle_deg) : "",
							  w, h, Pictures.percentValid(d));
				BufferedImage ai0 = ai, ki0 = ki;
				String at0 = at, kt0 = kt;
				return () -> {
					depth.show(di, big);
					bar.show(s);
					amplitude.show(ai0, small);
					ampCaption.setText(at0);
					confidence.show(ki0, small);
					confCaption.setText(kt0);
					caption.setText(ct);
					count.setText(++shown + (shown == 1 ? " frame" : " frames") + " shown since this view opened");
				};
			}
		};
	}
}

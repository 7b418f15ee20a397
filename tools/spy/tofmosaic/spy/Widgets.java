// Widgets - the pieces the tofmosaic views are built of: a picture shown at
// a whole-number scale (each pixel a square of scale x scale screen pixels,
// never smoothed, so that what is seen is the data), the colour bar of a
// scale with its ticks, and the frame a view lives in.
package tofmosaic.spy;

import java.awt.BorderLayout;
import java.awt.Color;
import java.awt.Dimension;
import java.awt.Font;
import java.awt.FontMetrics;
import java.awt.Graphics;
import java.awt.Graphics2D;
import java.awt.GraphicsEnvironment;
import java.awt.Insets;
import java.awt.Rectangle;
import java.awt.RenderingHints;
import java.awt.Window;
import java.awt.image.BufferedImage;
import java.beans.PropertyVetoException;
import javax.swing.JComponent;
import javax.swing.JDesktopPane;
import javax.swing.JInternalFrame;
import javax.swing.JLabel;
import javax.swing.SwingUtilities;

final class Widgets {
	private Widgets() {}

	/** A picture at a whole-number scale. */
	static final class Picture extends JComponent {
		private BufferedImage img;
		private int scale = 1;
		private final String empty;

		Picture(String name, String empty) {
			setName(name);
			this.empty = empty;
			setOpaque(true);
		}

		void show(BufferedImage img, int scale) {
			boolean resized = this.img == null || img == null || img.getWidth() != this.img.getWidth()
					  || img.getHeight() != this.img.getHeight() || scale != this.scale;
			this.img = img;
			this.scale = Math.max(1, scale);
			// what is drawn where, for the screenshot test (tests/tools/SpyProbe.java):
			// "WIDTH HEIGHT SCALE", the picture at the component's top left
			putClientProperty("tofmosaic.picture",
					  img == null ? null : img.getWidth() + " " + img.getHeight() + " " + this.scale);
			if (resized)
				revalidate();
			repaint();
		}

		@Override
		public Dimension getPreferredSize() {
			if (img == null)
				return new Dimension(176 * scale, 144 * scale);
			return new Dimension(img.getWidth() * scale, img.getHeight() * scale);
		}

		@Override
		protected void paintComponent(Graphics g0) {
			Graphics2D g = (Graphics2D)g0;
			g.setColor(Pictures.BACKGROUND);
			g.fillRect(0, 0, getWidth(), getHeight());
			if (img == null) {
				g.setColor(Pictures.TEXT);
				g.drawString(empty, 8, 20);
				return;
			}
			g.setRenderingHint(RenderingHints.KEY_INTERPOLATION, RenderingHints.VALUE_INTERPOLATION_NEAREST_NEIGHBOR);
			g.drawImage(img, 0, 0, img.getWidth() * scale, img.getHeight() * scale, null);
		}
	}

	/** The colour bar of a scale, its ticks in metres, and the no-data swatch. */
	static final class ColourBar extends JComponent {
		private Pictures.Scale s;
		private final String what;

		ColourBar(String name, String what) {
			setName(name);
			this.what = what;
			setOpaque(true);
			setFont(new Font(Font.SANS_SERIF, Font.PLAIN, 11));
		}

		void show(Pictures.Scale s) {
			this.s = s;
			repaint();
		}

		@Override
		public Dimension getPreferredSize() {
			return new Dimension(420, 62);
		}

		@Override
		protected void paintComponent(Graphics g0) {
			Graphics2D g = (Graphics2D)g0;
			g.setRenderingHint(RenderingHints.KEY_TEXT_ANTIALIASING, RenderingHints.VALUE_TEXT_ANTIALIAS_ON);
			g.setColor(Pictures.BACKGROUND);
			g.fillRect(0, 0, getWidth(), getHeight());
			if (s == null)
				return;
			FontMetrics fm = g.getFontMetrics();
			int pad = 8, bx = pad, by = 6, bh = 14, bw = Math.max(40, getWidth() - 2 * pad - 90);
			for (int x = 0; x < bw; x++) {
				g.setColor(new Color(s.rgbAt((double)x / (bw - 1))));
				g.drawLine(bx + x, by, bx + x, by + bh - 1);
			}
			g.setColor(Pictures.TEXT);
			g.drawRect(bx - 1, by - 1, bw + 1, bh + 1);
			int last = Integer.MIN_VALUE;
			for (double t = s.lo; t <= s.hi + 1e-9; t += s.step) {
				int x = bx + (int)Math.round((t - s.lo) / (s.hi - s.lo) * (bw - 1));
				g.drawLine(x, by + bh, x, by + bh + 3);
				String l = s.label(t);
				int tw = fm.stringWidth(l), tx = Math.min(Math.max(x - tw / 2, 0), getWidth() - tw);
				if (tx > last + 4) { // labels that would overlap are left out, the ticks stay
					g.drawString(l, tx, by + bh + 16);
					last = tx + tw;
				}
			}
			int sx = bx + bw + 14;
			g.setColor(Pictures.NO_DATA);
			g.fillRect(sx, by, 18, bh);
			g.setColor(Pictures.TEXT);
			g.drawRect(sx - 1, by - 1, 19, bh + 1);
			g.drawString("no data", sx + 24, by + 11);
			g.drawString(what, pad, by + bh + 34);
		}
	}

	static JLabel label(String name, String text) {
		JLabel l = new JLabel(text);
		l.setName(name);
		return l;
	}

	/**
	 * The view in desk, lcm-spy's window for one plugin: an internal frame
	 * filling it, the window grown to the view's size (up to the screen).
	 */
	static JInternalFrame open(JDesktopPane desk, String title, JComponent body) {
		JInternalFrame f = new JInternalFrame(title, true, true, true, true);
		f.setLayout(new BorderLayout());
		f.add(body, BorderLayout.CENTER);
		f.pack();
		f.setVisible(true);
		desk.add(f);
		try {
			f.setMaximum(true);
		} catch (PropertyVetoException e) {
			// stays its packed size
		}
		fit(f);
		return f;
	}

	/** Grow the window holding f so that f is shown at its preferred size. */
	static void fit(JInternalFrame f) {
		Window w = SwingUtilities.getWindowAncestor(f);
		if (w == null)
			return;
		Dimension want = f.getPreferredSize(), now = f.getSize();
		if (want.width <= now.width && want.height <= now.height)
			return;
		Insets in = w.getInsets();
		Rectangle screen = GraphicsEnvironment.getLocalGraphicsEnvironment().getMaximumWindowBounds();
		int ww = Math.min(screen.width, Math.max(w.getWidth(), want.width + in.left + in.right + 2));
		int wh = Math.min(screen.height, Math.max(w.getHeight(), want.height + in.top + in.bottom + 2));
		w.setSize(ww, wh);
		w.validate();
		if (w.getX() + ww > screen.x + screen.width || w.getY() + wh > screen.y + screen.height)
			w.setLocation(Math.max(screen.x, Math.min(w.getX(), screen.x + screen.width - ww)),
				      Math.max(screen.y, Math.min(w.getY(), screen.y + screen.height - wh)));
	}
}

// SpyProbe - a Java agent that reads lcm-spy's channel table, for
// tests/system/spy_xvfb.sh.
//
//   JAVA_TOOL_OPTIONS=-javaagent:probe.jar=OUT tools/tofmosaic-spy ...
//
// lcm-spy prints only "Found N LCM types" and decodes silently: whether it
// decoded a channel shows in its window, in the row's Type column (the
// class whose fingerprint matched, "?? <hex>" when none did), Num Msgs, and
// Undecodable (messages whose decode threw). The agent runs inside the real
// lcm-spy, started by the real tools/tofmosaic-spy, and every half second
// writes what the table shows to OUT, one tab-separated line per row
// (channel, type, messages, undecodable), replacing OUT whole, and a
// screenshot of the window to OUT.png.
//
// Views: when the file OUT.open appears, listing channels one a line, the
// agent double-clicks each one's row with the mouse (java.awt.Robot, real
// X events through lcm-spy's own listener), which opens the first plugin
// that handles the channel, as an operator would. From then on, each round
// it raises every other window in turn and writes what its components
// named "tofmosaic.*" show to OUT.views, replacing it whole:
//   NAME <tab> text <tab> TEXT            a label's text
//   NAME <tab> progress <tab> VALUE MAX   a progress bar
//   NAME <tab> picture <tab> W H SCALE    a picture: the screenshot of the
//                                         component is OUT.NAME.png
// and every component not named so is left alone; each view's whole window
// is OUT.tofmosaic.window-K.png, for a person reading a failure.
import java.awt.Component;
import java.awt.Container;
import java.awt.Frame;
import java.awt.Point;
import java.awt.Rectangle;
import java.awt.Robot;
import java.awt.Window;
import java.awt.event.InputEvent;
import java.awt.image.BufferedImage;
import java.io.File;
import java.util.ArrayList;
import java.util.HashSet;
import java.util.List;
import java.util.Set;
import javax.swing.JComponent;
import javax.swing.JLabel;
import javax.swing.JProgressBar;
import java.io.PrintWriter;
import java.nio.file.Files;
import java.nio.file.StandardCopyOption;
import javax.imageio.ImageIO;
import javax.swing.JTable;
import javax.swing.SwingUtilities;
import javax.swing.table.TableModel;

public class SpyProbe {
	public static void premain(String out) {
		// JAVA_TOOL_OPTIONS reaches every JVM of the test, javac and jar too
		if (!System.getProperty("sun.java.command", "").startsWith("lcm.spy.Spy"))
			return;
		Thread t = new Thread(() -> loop(new File(out)), "spy-probe");
		t.setDaemon(true); // lcm-spy's own life decides the process's
		t.start();
	}

	private static JTable findTable(Component c) {
		if (c instanceof JTable)
			return (JTable) c;
		if (c instanceof Container)
			for (Component k : ((Container) c).getComponents()) {
				JTable t = findTable(k);
				if (t != null)
					return t;
			}
		return null;
	}

	private static int column(TableModel m, String name) {
		for (int i = 0; i < m.getColumnCount(); i++)
			if (name.equals(m.getColumnName(i)))
				return i;
		throw new IllegalStateException("lcm-spy's table has no column '" + name + "'");
	}

	private static void replace(File tmp, File dst) throws java.io.IOException {
		Files.move(tmp.toPath(), dst.toPath(), StandardCopyOption.REPLACE_EXISTING,
			   StandardCopyOption.ATOMIC_MOVE);
	}

	private static final Set<String> opened = new HashSet<>();

	/** Double-click the rows of the channels listed in OUT.open not yet opened. */
	private static void openViews(File out, Robot robot, JTable[] table) throws Exception {
		File req = new File(out.getPath() + ".open");
		if (!req.exists() || table[0] == null)
			return;
		for (String ch : Files.readAllLines(req.toPath())) {
			if (ch.isEmpty() || opened.contains(ch))
				continue;
			Point[] at = { null };
			SwingUtilities.invokeAndWait(() -> {
				JTable t = table[0];
				int col = t.getColumnModel().getColumnIndex("Channel");
				for (int r = 0; r < t.getRowCount(); r++)
					if (ch.equals(String.valueOf(t.getValueAt(r, col)))) {
						Rectangle cell = t.getCellRect(r, col, true);
						Point p = t.getLocationOnScreen();
						at[0] = new Point(p.x + cell.x + cell.width / 2, p.y + cell.y + cell.height / 2);
					}
			});
			if (at[0] == null)
				continue;
			Window main = SwingUtilities.getWindowAncestor(table[0]);
			int before = Window.getWindows().length;
			main.toFront();
			robot.waitForIdle();
			robot.mouseMove(at[0].x, at[0].y);
			for (int k = 0; k < 2; k++) {
				robot.mousePress(InputEvent.BUTTON1_DOWN_MASK);
				robot.mouseRelease(InputEvent.BUTTON1_DOWN_MASK);
				robot.delay(60);
			}
			robot.waitForIdle();
			// opened when lcm-spy made the view's window; else tried again next round
			Window view = null;
			for (int n = 0; n < 40 && view == null; n++) {
				Window[] all = Window.getWindows();
				if (all.length > before && all[all.length - 1].isShowing())
					view = all[all.length - 1];
				else
					robot.delay(50);
			}
			if (view == null) {
				System.err.println("spy-probe: double-clicked " + ch + ", no window came");
				continue;
			}
			// lcm-spy titles a plugin's window with its channel; a row that
			// moved under the mouse (a new channel listed) opened another
			String title = view instanceof Frame ? ((Frame) view).getTitle() : "";
			if (!ch.equals(title)) {
				System.err.println("spy-probe: double-clicked " + ch + ", opened '" + title + "': closed, again next round");
				Window wrong = view;
				SwingUtilities.invokeAndWait(wrong::dispose);
				continue;
			}
			// no window manager under Xvfb: each view gets a place of its own,
			// side by side, so that none covers another
			Point place = new Point(960 * (opened.size() % 2), 600 * (opened.size() / 2));
			Window v = view;
			SwingUtilities.invokeAndWait(() -> v.setLocation(place));
			opened.add(ch);
			System.err.println("spy-probe: double-clicked " + ch + " at " + at[0].x + "," + at[0].y + ", its view at "
					   + place.x + "," + place.y);
		}
	}

	/** The screen in r once it stops changing (a raised window repaints), at most about 2 s. */
	private static BufferedImage settled(Robot robot, Rectangle r) {
		BufferedImage a = robot.createScreenCapture(r);
		for (int n = 0; n < 10; n++) {
			robot.delay(100);
			BufferedImage b = robot.createScreenCapture(r);
			if (same(a, b))
				return b;
			a = b;
		}
		return a;
	}

	private static boolean same(BufferedImage a, BufferedImage b) {
		if (a.getWidth() != b.getWidth() || a.getHeight() != b.getHeight())
			return false;
		for (int y = 0; y < a.getHeight(); y++)
			for (int x = 0; x < a.getWidth(); x++)
				if (a.getRGB(x, y) != b.getRGB(x, y))
					return false;
		return true;
	}

	private static void named(Component c, List<Component> found) {
		if (c.getName() != null && c.getName().startsWith("tofmosaic."))
			found.add(c);
		if (c instanceof Container)
			for (Component k : ((Container) c).getComponents())
				named(k, found);
	}

	/** What the views show, each window raised in turn for its screenshots. */
	private static void readViews(File out, Robot robot, Frame spy) throws Exception {
		if (opened.isEmpty())
			return;
		StringBuilder sb = new StringBuilder();
		int k = 0;
		for (Window w : Window.getWindows()) {
			if (w == spy || !w.isShowing())
				continue;
			List<Component> found = new ArrayList<>();
			SwingUtilities.invokeAndWait(() -> named(w, found));
			if (found.isEmpty())
				continue;
			w.toFront();
			robot.waitForIdle();
			settled(robot, w.getBounds());
			File whole = new File(out.getPath() + ".tofmosaic.window-" + k + ".png.tmp");
			ImageIO.write(robot.createScreenCapture(w.getBounds()), "png", whole);
			replace(whole, new File(out.getPath() + ".tofmosaic.window-" + k++ + ".png"));
			for (Component c : found) {
				String[] line = { null };
				Rectangle[] r = { null };
				SwingUtilities.invokeAndWait(() -> {
					if (!c.isShowing())
						return;
					if (c instanceof JLabel) {
						line[0] = "text\t" + ((JLabel) c).getText();
					} else if (c instanceof JProgressBar) {
						JProgressBar b = (JProgressBar) c;
						line[0] = "progress\t" + b.getValue() + " " + b.getMaximum();
					} else if (c instanceof JComponent) {
						Object d = ((JComponent) c).getClientProperty("tofmosaic.picture");
						line[0] = "picture\t" + (d == null ? "" : d);
						r[0] = new Rectangle(c.getLocationOnScreen(), c.getSize());
					}
				});
				if (line[0] == null)
					continue;
				if (r[0] != null) {
					BufferedImage shot = settled(robot, r[0]);
					File png = new File(out.getPath() + "." + c.getName() + ".png.tmp");
					ImageIO.write(shot, "png", png);
					replace(png, new File(out.getPath() + "." + c.getName() + ".png"));
				}
				sb.append(c.getName()).append('\t').append(line[0].replace('\n', ' ')).append('\n');
			}
		}
		File tmp = new File(out.getPath() + ".views.tmp");
		try (PrintWriter pw = new PrintWriter(tmp, "UTF-8")) {
			pw.print(sb);
		}
		replace(tmp, new File(out.getPath() + ".views"));
	}

	private static void loop(File out) {
		Robot robot;
		try {
			robot = new Robot();
		} catch (Exception e) {
			System.err.println("spy-probe: no Robot: " + e);
			return;
		}
		JTable[] table = { null };
		for (;;) {
			try {
				Thread.sleep(500);
				StringBuilder sb = new StringBuilder();
				Frame[] shown = new Frame[1];
				// Swing is read on its own thread
				SwingUtilities.invokeAndWait(() -> {
					for (Frame f : Frame.getFrames()) {
						JTable t = f.isShowing() ? findTable(f) : null;
						if (t == null)
							continue;
						shown[0] = f;
						table[0] = t;
						TableModel m = t.getModel();
						int ch = column(m, "Channel"), ty = column(m, "Type"),
						    num = column(m, "Num Msgs"), bad = column(m, "Undecodable");
						for (int r = 0; r < m.getRowCount(); r++)
							sb.append(m.getValueAt(r, ch)).append('\t').append(m.getValueAt(r, ty))
							  .append('\t').append(m.getValueAt(r, num)).append('\t')
							  .append(m.getValueAt(r, bad)).append('\n');
					}
				});
				if (shown[0] == null)
					continue;
				// the window as drawn, for a person reading a failure; before
				// the rows, so that it is at least as new as they are
				File png = new File(out.getPath() + ".png.tmp");
				ImageIO.write(robot.createScreenCapture(shown[0].getBounds()), "png", png);
				replace(png, new File(out.getPath() + ".png"));
				File tmp = new File(out.getPath() + ".tmp");
				try (PrintWriter w = new PrintWriter(tmp, "UTF-8")) {
					w.print(sb);
				}
				replace(tmp, out);
				openViews(out, robot, table);
				readViews(out, robot, shown[0]);
			} catch (Exception e) {
				System.err.println("spy-probe: " + e);
			}
		}
	}
}

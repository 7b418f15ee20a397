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
import java.awt.Component;
import java.awt.Container;
import java.awt.Frame;
import java.awt.Robot;
import java.io.File;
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

	private static void loop(File out) {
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
				ImageIO.write(new Robot().createScreenCapture(shown[0].getBounds()), "png", png);
				replace(png, new File(out.getPath() + ".png"));
				File tmp = new File(out.getPath() + ".tmp");
				try (PrintWriter w = new PrintWriter(tmp, "UTF-8")) {
					w.print(sb);
				}
				replace(tmp, out);
			} catch (Exception e) {
				System.err.println("spy-probe: " + e);
			}
		}
	}
}

// View - what the three tofmosaic plugins of lcm-spy share. lcm-spy finds a
// plugin by scanning its class path for classes implementing
// lcm.spy.SpyPlugin, asks canHandle(fingerprint) of each channel, and
// offers the plugin's action in the channel's right-click menu (a double
// click opens the first plugin that can handle the channel). It calls
// getAction(null, null) once only for the action's name, then, to open a
// view, getAction(desk, channel) on a new window's desktop.
//
// A view follows the channel as lcm-spy decodes it: lcm-spy keeps the last
// message it decoded on the channel in ChannelData.last, and a view looks
// at it ten times a second and redraws when it changed. So a view needs no
// LCM instance of its own, and shows exactly what lcm-spy decoded, on the
// URL lcm-spy listens to. The decoding and drawing of a message (a mosaic
// is up to 16 M pixels) run on a thread of the view's own, one message at
// a time; messages that come meanwhile are skipped to the newest, and only
// putting the result on screen runs on Swing's thread.
package tofmosaic.spy;

import java.awt.Window;
import java.awt.event.ActionEvent;
import java.awt.event.WindowAdapter;
import java.awt.event.WindowEvent;
import java.util.concurrent.ExecutorService;
import java.util.concurrent.Executors;
import javax.swing.AbstractAction;
import javax.swing.Action;
import javax.swing.JComponent;
import javax.swing.JDesktopPane;
import javax.swing.JInternalFrame;
import javax.swing.SwingUtilities;
import javax.swing.Timer;
import javax.swing.event.InternalFrameAdapter;
import javax.swing.event.InternalFrameEvent;

import lcm.spy.ChannelData;

abstract class View {
	/** The type's LCM fingerprint. */
	abstract long fingerprint();

	/** The action's name in lcm-spy's menu. */
	abstract String name();

	/** A new view of channel; prepare(...) is then called with each message. */
	abstract Shown create(ChannelData channel);

	interface Shown {
		JComponent body();

		/**
		 * Off Swing's thread: decode and draw msg, the channel's last
		 * decoded message; returns what puts it on the components, which
		 * runs on Swing's thread.
		 */
		Runnable prepare(Object msg);

		/** On Swing's thread: msg could not be shown, and why. */
		void failed(Object msg, String why);

		/** Called at every look, message or not (for ages). */
		default void tick() {}
	}

	// lcm-spy takes as plugins the classes that name SpyPlugin themselves
	// (Class.getInterfaces), so each view says "implements SpyPlugin"
	public boolean canHandle(long fp) {
		return fp == fingerprint();
	}

	public Action getAction(JDesktopPane desk, ChannelData channel) {
		return new AbstractAction(name()) {
			@Override
			public void actionPerformed(ActionEvent e) {
				if (desk != null && channel != null)
					start(desk, channel);
			}
		};
	}

	private void start(JDesktopPane desk, ChannelData channel) {
		Shown s = create(channel);
		JInternalFrame f = Widgets.open(desk, channel.name + ": " + name(), s.body());
		ExecutorService drawer = Executors.newSingleThreadExecutor(r -> {
			Thread t = new Thread(r, "tofmosaic view " + channel.name);
			t.setDaemon(true);
			return t;
		});
		Object[] seen = { null };
		boolean[] busy = { false };
		Timer t = new Timer(100, e -> {
			Object last = channel.last;
			if (last != null && last != seen[0] && !busy[0]) {
				seen[0] = last;
				busy[0] = true;
				drawer.execute(() -> {
					Runnable put;
					try {
						put = s.prepare(last);
					} catch (RuntimeException | OutOfMemoryError x) {
						put = () -> s.failed(last, x.toString());
					}
					Runnable p = put;
					SwingUtilities.invokeLater(() -> {
						busy[0] = false;
						p.run();
						Widgets.fit(f);
					});
				});
			}
			s.tick();
		});
		t.setInitialDelay(0);
		t.start();
		Runnable stop = () -> {
			t.stop();
			drawer.shutdownNow();
		};
		f.addInternalFrameListener(new InternalFrameAdapter() {
			@Override
			public void internalFrameClosed(InternalFrameEvent e) {
				stop.run();
			}
		});
		// lcm-spy's window only hides when closed: closing it ends the view
		Window w = SwingUtilities.getWindowAncestor(f);
		if (w != null)
			w.addWindowListener(new WindowAdapter() {
				@Override
				public void windowClosing(WindowEvent e) {
					stop.run();
					w.dispose();
				}
			});
	}
}

// StatusView - status_t in lcm-spy for an operator: the state, stop n of N
// with a progress bar, the turntable's angle, each part's health in its
// colour with its detail line, the last error, the daemon's counters, and
// how long ago the last status came (the daemon sends one every
// [lcm] status_period_s: an age growing past that means the box went quiet).
package tofmosaic.spy;

import java.awt.BorderLayout;
import java.awt.Color;
import java.awt.Font;
import java.awt.GridBagConstraints;
import java.awt.GridBagLayout;
import java.awt.Insets;
import java.util.Arrays;
import javax.swing.BorderFactory;
import javax.swing.BoxLayout;
import javax.swing.JComponent;
import javax.swing.JLabel;
import javax.swing.JPanel;
import javax.swing.JProgressBar;

import lcm.spy.ChannelData;
import lcm.spy.SpyPlugin;
import tofmosaic.status_t;

public class StatusView extends View implements SpyPlugin {
	@Override
	long fingerprint() {
		return status_t.LCM_FINGERPRINT;
	}

	@Override
	String name() {
		return "Scan status (tofmosaic)";
	}

	static final Color OK = new Color(0, 150, 60), DEGRADED = new Color(205, 140, 0),
			   FAILED = new Color(200, 30, 30), ABSENT = new Color(120, 120, 120);

	static String health(byte h) {
		switch (h) {
		case status_t.HEALTH_OK: return "ok";
		case status_t.HEALTH_DEGRADED: return "degraded";
		case status_t.HEALTH_FAILED: return "failed";
		case status_t.HEALTH_ABSENT: return "absent";
		default: return "health " + h;
		}
	}

	static Color colour(byte h) {
		switch (h) {
		case status_t.HEALTH_OK: return OK;
		case status_t.HEALTH_DEGRADED: return DEGRADED;
		case status_t.HEALTH_FAILED: return FAILED;
		default: return ABSENT;
		}
	}

	@Override
	Shown create(ChannelData channel) {
		return new Shown() {
			final JLabel state = Widgets.label("tofmosaic.status.state", "waiting for a status on " + channel.name);
			final JLabel scan = Widgets.label("tofmosaic.status.scan", " ");
			final JLabel stop = Widgets.label("tofmosaic.status.stop", " ");
			final JProgressBar progress = new JProgressBar();
			final JLabel error = Widgets.label("tofmosaic.status.error", " ");
			final JLabel counters = Widgets.label("tofmosaic.status.counters", " ");
			final JLabel age = Widgets.label("tofmosaic.status.age", " ");
			final JPanel parts = new JPanel(new GridBagLayout());
			final JPanel rows = new JPanel(), body = new JPanel(new BorderLayout());
			long receivedAt;
			{
				progress.setName("tofmosaic.status.progress");
				progress.setStringPainted(true);
				state.setFont(state.getFont().deriveFont(Font.BOLD, 20f));
				parts.setName("tofmosaic.status.parts");
				parts.setBorder(BorderFactory.createTitledBorder("parts"));
				rows.setLayout(new BoxLayout(rows, BoxLayout.Y_AXIS));
				rows.setBorder(BorderFactory.createEmptyBorder(8, 10, 8, 10));
				for (JComponent c : new JComponent[] { state, scan, stop, progress, parts, error, counters, age }) {
					c.setAlignmentX(0f);
					rows.add(c);
				}
				body.add(rows, BorderLayout.NORTH); // the rows at their height, the rest blank
			}

			@Override
			public JComponent body() {
				return body;
			}

			@Override
			public void failed(Object o, String why) {
				state.setText("cannot show the status: " + why);
			}

			@Override
			public Runnable prepare(Object o) {
				return () -> put((status_t)o); // a few labels: all on Swing's thread
			}

			void put(status_t s) {
				receivedAt = System.nanoTime();
				String id = Pictures.text(s.scan_id), err = Pictures.text(s.last_error);
				state.setText(Pictures.text(s.state_name));
				state.setForeground(s.state == status_t.STATE_ERROR ? FAILED : null);
				scan.setText(id.isEmpty() ? "no scan yet" : "scan " + id + "   " + Pictures.text(s.scan_dir));
				stop.setText(String.format("stop %d of %d, turntable at %.2f\u00b0", s.frames_done,
							   s.frames_planned, s.angle_deg));
				progress.setMaximum(Math.max(1, s.frames_planned));
				progress.setValue(Math.min(s.frames_done, Math.max(1, s.frames_planned)));
				progress.setString(s.frames_done + " / " + s.frames_planned);
				error.setText(err.isEmpty() ? "no error" : "last error: " + err);
				error.setForeground(err.isEmpty() ? null : FAILED);
				counters.setText(String.format("scans: %d completed, %d failed, %d unprocessed;  frames: %d published, %d dropped;  %d commands refused",
							       s.scans_completed, s.scans_failed, s.scans_unprocessed,
							       s.frames_published, s.frames_dropped, s.commands_refused));
				String[] names = new String[Math.max(0, s.nparts)];
				for (int i = 0; i < names.length; i++)
					names[i] = Pictures.text(s.part_name[i]);
				if (!Arrays.equals(names, shownParts))
					layoutParts(names);
				for (int i = 0; i < names.length; i++) {
					Color col = colour(s.part_health[i]);
					partLabels[i][0].setForeground(col);
					partLabels[i][1].setForeground(col);
					partLabels[i][1].setText(health(s.part_health[i]));
					partLabels[i][2].setText(Pictures.text(s.part_detail[i]));
				}
				parts.revalidate();
				parts.repaint();
				tick();
			}

			String[] shownParts;
			JLabel[][] partLabels;

			/** One row per part (dot and name, health, detail), kept while the parts stay the same. */
			void layoutParts(String[] names) {
				parts.removeAll();
				partLabels = new JLabel[names.length][];
				GridBagConstraints c = new GridBagConstraints();
				c.anchor = GridBagConstraints.WEST;
				c.insets = new Insets(1, 4, 1, 8);
				for (int i = 0; i < names.length; i++) {
					partLabels[i] = new JLabel[] {
						Widgets.label("tofmosaic.status.part." + names[i], "\u25cf " + names[i]),
						Widgets.label("tofmosaic.status.health." + names[i], ""),
						Widgets.label("tofmosaic.status.detail." + names[i], ""),
					};
					c.gridy = i;
					for (int k = 0; k < 3; k++) {
						c.gridx = k;
						parts.add(partLabels[i][k], c);
					}
				}
				shownParts = names;
			}

			@Override
			public void tick() {
				if (receivedAt != 0)
					age.setText(String.format("status %.1f s ago", (System.nanoTime() - receivedAt) / 1e9));
			}
		};
	}
}

#!/usr/bin/python3
"""noise_model.py - the held-out family's SR4000 noise and confidence model,
estimated from real static frames.

    tools/heldout/noise_model.py [--data DIR] [--out FILE] [--quiet]

DIR defaults to ../shared/data/sr4000/ualr_translation (relative to the
repository root); FILE to tools/heldout/noise_model.json.

Data: ualr_translation/Y1 and Y2, four frames each of a static camera (MESA's
text export: z, x, y in metres, amplitude, confidence 0..7). Per pixel and
position: the spread over the 4 frames of z (std, ddof=1) and of amplitude,
the mean amplitude, the median range r = |(x, y, z)| and the mean confidence.

"Tune on one half, report the other": every coefficient is fitted on Y1 only;
the script then prints how well the model predicts Y2 (predicted / observed
per amplitude bin), which is the held-out check.

Robust selection of pixels (the same for Y1 and Y2):
  - no frame reads z < 0.3 m (range wrap past 5 m reads near zero) and
    r < 4.85 m (too close to the wrap for a clean spread);
  - the mean amplitude is >= 30 and no frame reads amplitude 0;
  - not at a depth edge: the 3x3 neighbourhood of the median z spans < 0.15 m
    (flying pixels);
  - bins (log amplitude x range) with fewer than 30 pixels are not used.
The std of 4 samples is noisy; a bin's sigma is median(std) / 0.8881 (the
median of a chi distribution with 3 degrees of freedom), which is insensitive
to the odd outlier pixel.

Models (fitted by Levenberg-Marquardt on log sigma over the bins, weighted by
sqrt(pixels in the bin)):
  depth:      sigma_z(A, r) = sqrt(a^2 + (b * r^p / A^q)^2)        [m]
  amplitude:  sigma_A(A, r) = e0 * r^e1 * A^e2                       [raw]
  confidence: E[conf] / 7 = 1 / (1 + (sigma_z(A, r) / s50)^m)        [0..1]
where A is the amplitude as this recording exports it. This export's
amplitude does not fall as 1/r^2 on the uniform floor (it is "grey",
distance-compensated, as MESA's AM_CONV_GRAY does); the script prints the
floor's log-log slope as evidence. The generator therefore uses A =
raw * (r / r_ref)^2 with r_ref = 2 m when it evaluates these models, and
writes the raw (uncompensated, cos/r^2) amplitude, scaled so that at 1-3 m it
lies in the same units as this recording (see "amplitude_scale").
"""
import argparse
import json
import os
import sys

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

CHI3_MEDIAN = 0.8881  # median of s/sigma for n=4 Gaussian samples (ddof=1)


def load_mesa_dat(path):
    secs, cur, rows = {}, None, []
    with open(path) as f:
        for line in f:
            if line.startswith('%'):
                if cur is not None:
                    secs[cur] = rows
                cur, rows = line.strip('% \n'), []
            elif line.strip():
                rows.append([float(v) for v in line.split()])
    secs[cur] = rows
    need = {'z': 'Calibrated Distance', 'x': 'Calibrated xVector', 'y': 'Calibrated yVector',
            'amp': 'Amplitude', 'conf': 'Confidence map'}
    out = {}
    for k, name in need.items():
        a = np.array(secs[name], dtype=float)
        if a.shape != (144, 176):
            raise ValueError('%s: section %r is %s, expected 144x176' % (path, name, a.shape))
        out[k] = a
    return out


def position_stats(d):
    frames = [load_mesa_dat(os.path.join(d, 'frm_%04d.dat' % i)) for i in range(1, 5)]
    st = {k: np.stack([f[k] for f in frames]) for k in frames[0]}
    Z, A, C = st['z'], st['amp'], st['conf']
    R = np.sqrt(st['x'] ** 2 + st['y'] ** 2 + Z ** 2)
    zmed = np.median(Z, 0)
    win = sliding_window_view(np.pad(zmed, 1, mode='edge'), (3, 3)).reshape(144, 176, 9)
    edge = win.max(-1) - win.min(-1)
    s = dict(sz=Z.std(0, ddof=1), sa=A.std(0, ddof=1), amp=A.mean(0), r=np.median(R, 0),
             conf=C.mean(0), conf_sd=C.std(0, ddof=1), Z=Z, A=A, R=R,
             x=st['x'].mean(0), y=st['y'].mean(0), zmed=zmed)
    s['ok'] = ((Z.min(0) > 0.3) & (s['r'] < 4.85) & (s['amp'] >= 30) & (A.min(0) > 0) & (edge < 0.15))
    return s


AMP_BINS = np.exp(np.linspace(np.log(30), np.log(4000), 15))
R_BINS = np.arange(0.5, 5.01, 0.5)


def bins(s, key, min_n=30):
    """(amp centre, r centre, observed sigma, n, mask) per populated bin."""
    out = []
    for i in range(len(AMP_BINS) - 1):
        for j in range(len(R_BINS) - 1):
            m = s['ok'] & (s['amp'] >= AMP_BINS[i]) & (s['amp'] < AMP_BINS[i + 1]) & \
                (s['r'] >= R_BINS[j]) & (s['r'] < R_BINS[j + 1])
            n = int(m.sum())
            if n >= min_n:
                out.append((np.median(s['amp'][m]), np.median(s['r'][m]),
                            np.median(s[key][m]) / CHI3_MEDIAN, n, m))
    return out


def lm(f, x0, y, w, iters=200):
    """Levenberg-Marquardt on sum(w * (f(x) - y)^2), numerical Jacobian."""
    x = np.array(x0, dtype=float)
    lam = 1e-2

    def cost(x):
        return float(np.sum(w * (f(x) - y) ** 2))
    c = cost(x)
    for _ in range(iters):
        r = f(x) - y
        J = np.empty((len(y), len(x)))
        for k in range(len(x)):
            h = 1e-6 * max(1.0, abs(x[k]))
            xp = x.copy()
            xp[k] += h
            J[:, k] = (f(xp) - f(x)) / h
        H = J.T @ (w[:, None] * J)
        g = J.T @ (w * r)
        improved = False
        for _ in range(20):
            dx = -np.linalg.solve(H + lam * np.diag(np.diag(H) + 1e-12), g)
            cn = cost(x + dx)
            if cn < c:
                x, c, lam, improved = x + dx, cn, lam * 0.3, True
                break
            lam *= 10
        if not improved or np.max(np.abs(dx)) < 1e-10:
            break
    return x, c


def sigma_z(params, A, r):
    a, b, p, q = params
    return np.sqrt(a ** 2 + (b * r ** p / A ** q) ** 2)


def main():
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--data', default=os.path.join(os.path.dirname(root), 'shared', 'data', 'sr4000',
                                                   'ualr_translation'))
    ap.add_argument('--out', default=os.path.join(root, 'tools', 'heldout', 'noise_model.json'))
    ap.add_argument('--quiet', action='store_true')
    args = ap.parse_args()
    say = (lambda *a: None) if args.quiet else print

    if not os.path.isdir(os.path.join(args.data, 'Y1')):
        print('noise_model: %s/Y1 not found (the real SR4000 recordings)' % args.data, file=sys.stderr)
        return 1
    Y1 = position_stats(os.path.join(args.data, 'Y1'))
    Y2 = position_stats(os.path.join(args.data, 'Y2'))
    say('pixels kept by the robust selection: Y1 %.1f %%, Y2 %.1f %%' % (100 * Y1['ok'].mean(), 100 * Y2['ok'].mean()))

    # ---- depth noise, fitted on Y1 -------------------------------------------------------------
    b1 = bins(Y1, 'sz')
    A1 = np.array([b[0] for b in b1]); r1 = np.array([b[1] for b in b1])
    s1 = np.array([b[2] for b in b1]); n1 = np.array([b[3] for b in b1], dtype=float)
    w1 = np.sqrt(n1)
    candidates = {
        'sqrt(a^2+(b r^p/A^q)^2)': (lambda x: np.log(sigma_z(x, A1, r1)), [0.003, 1.0, 1.5, 0.7]),
        'fixed p=2,q=1': (lambda x: np.log(sigma_z([x[0], x[1], 2.0, 1.0], A1, r1)), [0.003, 1.0]),
        'fixed p=0,q=0.5 (shot noise in A)': (lambda x: np.log(sigma_z([x[0], x[1], 0.0, 0.5], A1, r1)),
                                               [0.003, 0.5]),
    }
    fits = {}
    for name, (f, x0) in candidates.items():
        x, c = lm(f, x0, np.log(s1), w1)
        rms = np.sqrt(c / w1.sum())
        fits[name] = (x, rms)
        say('depth model %-36s Y1 weighted rms of log(sigma) %.3f  params %s' % (name, rms, np.round(x, 5)))
    zp, zrms = fits['sqrt(a^2+(b r^p/A^q)^2)']
    zp = [abs(zp[0]), zp[1], zp[2], zp[3]]

    def check(S, key, pred_fn, label):
        rows = []
        for i in range(len(AMP_BINS) - 1):
            m = S['ok'] & (S['amp'] >= AMP_BINS[i]) & (S['amp'] < AMP_BINS[i + 1])
            if m.sum() < 30:
                continue
            obs = np.median(S[key][m]) / CHI3_MEDIAN
            pred = np.median(pred_fn(S['amp'][m], S['r'][m]))
            rows.append(dict(amp_lo=round(float(AMP_BINS[i]), 1), amp_hi=round(float(AMP_BINS[i + 1]), 1),
                             pixels=int(m.sum()), observed=float(obs), predicted=float(pred),
                             ratio=float(pred / obs)))
        say('%s: predicted / observed per amplitude bin' % label)
        for rw in rows:
            say('   amp %6.0f-%6.0f  n=%5d  observed %8.4f  predicted %8.4f  ratio %.2f' %
                (rw['amp_lo'], rw['amp_hi'], rw['pixels'], rw['observed'], rw['predicted'], rw['ratio']))
        rat = np.array([rw['ratio'] for rw in rows])
        say('   median ratio %.3f, range %.2f..%.2f' % (np.median(rat), rat.min(), rat.max()))
        return rows, float(np.median(rat))

    pz = lambda A, r: sigma_z(zp, A, r)
    z_y1, z_y1_med = check(Y1, 'sz', pz, 'depth sigma [m], Y1 (the fit half)')
    z_y2, z_y2_med = check(Y2, 'sz', pz, 'depth sigma [m], Y2 (held out)')

    # ---- amplitude noise -------------------------------------------------------------------------
    ba = bins(Y1, 'sa')
    Aa = np.array([b[0] for b in ba]); ra = np.array([b[1] for b in ba])
    sa = np.array([b[2] for b in ba]); wa = np.sqrt(np.array([b[3] for b in ba], dtype=float))
    fa = lambda x: x[0] + x[1] * np.log(ra) + x[2] * np.log(Aa)
    ea, ca = lm(fa, [np.log(5.0), 1.0, 0.3], np.log(sa), wa)
    ep = [float(np.exp(ea[0])), float(ea[1]), float(ea[2])]
    say('amplitude noise sigma_A = %.4g * r^%.3f * A^%.3f  (Y1 rms of log %.3f)' % (ep[0], ep[1], ep[2],
                                                                                  np.sqrt(ca / wa.sum())))
    pa = lambda A, r: ep[0] * r ** ep[1] * A ** ep[2]
    a_y1, a_y1_med = check(Y1, 'sa', pa, 'amplitude sigma [raw], Y1 (the fit half)')
    a_y2, a_y2_med = check(Y2, 'sa', pa, 'amplitude sigma [raw], Y2 (held out)')

    # ---- confidence ------------------------------------------------------------------------------
    bc = []
    for i in range(len(AMP_BINS) - 1):
        for j in range(len(R_BINS) - 1):
            m = Y1['ok'] & (Y1['amp'] >= AMP_BINS[i]) & (Y1['amp'] < AMP_BINS[i + 1]) & \
                (Y1['r'] >= R_BINS[j]) & (Y1['r'] < R_BINS[j + 1])
            if m.sum() >= 30:
                bc.append((np.median(Y1['amp'][m]), np.median(Y1['r'][m]), Y1['conf'][m].mean() / 7.0, m.sum()))
    Ac = np.array([b[0] for b in bc]); rc = np.array([b[1] for b in bc])
    cc = np.array([b[2] for b in bc]); wc = np.sqrt(np.array([b[3] for b in bc], dtype=float))
    fc = lambda x: 1.0 / (1.0 + (sigma_z(zp, Ac, rc) / np.exp(x[0])) ** x[1])
    xc, cst = lm(fc, [np.log(0.08), 2.0], cc, wc)
    s50, mexp = float(np.exp(xc[0])), float(xc[1])
    say('confidence E[conf]/7 = 1/(1+(sigma_z/%.4f m)^%.3f)  (Y1 weighted rms %.3f of full scale)' %
        (s50, mexp, np.sqrt(cst / wc.sum())))

    def conf_check(S, label):
        m = S['ok']
        pred = 1.0 / (1.0 + (sigma_z(zp, S['amp'][m], S['r'][m]) / s50) ** mexp)
        obs = S['conf'][m] / 7.0
        rows = []
        for i in range(len(AMP_BINS) - 1):
            mm = (S['amp'][m] >= AMP_BINS[i]) & (S['amp'][m] < AMP_BINS[i + 1])
            if mm.sum() >= 30:
                rows.append(dict(amp_lo=round(float(AMP_BINS[i]), 1), pixels=int(mm.sum()),
                                 observed=float(obs[mm].mean()), predicted=float(pred[mm].mean())))
        say('%s: mean confidence (fraction of full scale) per amplitude bin' % label)
        for rw in rows:
            say('   amp >= %6.0f  n=%5d  observed %.3f  predicted %.3f' % (rw['amp_lo'], rw['pixels'],
                                                                       rw['observed'], rw['predicted']))
        mae = float(np.mean(np.abs(pred - obs)))
        say('   per-pixel mean |predicted - observed| %.3f of full scale' % mae)
        return rows, mae
    c_y1, c_y1_mae = conf_check(Y1, 'confidence, Y1 (the fit half)')
    c_y2, c_y2_mae = conf_check(Y2, 'confidence, Y2 (held out)')
    mid = Y1['ok'] & (Y1['conf'] > 0.5) & (Y1['conf'] < 6.5)
    conf_sd = float(np.sqrt(np.mean(Y1['conf_sd'][mid] ** 2)) / 7.0)  # rms: the export is quantised to 0..7
    say('confidence frame-to-frame sd (Y1, away from the ends) %.3f of full scale' % conf_sd)

    # ---- amplitude scale and the "grey" evidence ------------------------------------------------
    scale = {}
    for nm, S in (('Y1', Y1), ('Y2', Y2)):
        m = S['ok'] & (S['r'] >= 1.0) & (S['r'] <= 3.0)
        scale[nm] = [float(v) for v in np.percentile(S['amp'][m], [5, 25, 50, 75, 95])]
    say('amplitude percentiles (5,25,50,75,95) at 1-3 m: Y1 %s, Y2 %s' % (np.round(scale['Y1']), np.round(scale['Y2'])))
    # the floor of Y1: a plane through the bottom rows; log(A / cos) vs log r
    X, Yv, Zm = Y1['x'], Y1['y'], Y1['zmed']
    P = np.c_[X[115:, 30:150].ravel(), Yv[115:, 30:150].ravel(), Zm[115:, 30:150].ravel()]
    c0 = P.mean(0)
    nrm = np.linalg.svd(P - c0)[2][2]
    dpl = -nrm @ c0
    dist = np.abs(X * nrm[0] + Yv * nrm[1] + Zm * nrm[2] + dpl)
    fl = (dist < 0.03) & Y1['ok'] & (np.abs(np.arange(176)[None, :] - 88) < 30) & (Y1['r'] > 0.8) & (Y1['r'] < 4)
    cosi = np.abs(dpl) / Y1['r']
    slope = float(np.polyfit(np.log(Y1['r'][fl]), np.log(Y1['amp'][fl] / cosi[fl]), 1)[0])
    say('Y1 floor (camera %.2f m above it, %d pixels): log(A/cos(incidence)) vs log(r) slope %.2f '
        '(raw 1/r^2 light would give -2: this export is distance-compensated)' % (abs(dpl), fl.sum(), slope))

    # ---- valid-pixel statistics of the real frames (for comparison with the simulation) --------
    real_stats = {}
    for nm, S in (('Y1', Y1), ('Y2', Y2)):
        Z0, A0 = S['Z'][0], S['A'][0]
        real_stats[nm] = dict(frac_z_over_0p1=float((Z0 > 0.1).mean()),
                              frac_amp_zero=float((A0 == 0).mean()),
                              amp_percentiles_1_50_99=[float(v) for v in np.percentile(A0, [1, 50, 99])],
                              frac_conf_ge_2_of_7=float((S['conf'] >= 2).mean()))

    # ---- a second, independent check: the other camera (ualr_pair, raw 16-bit frames) ----------
    pair = {}
    pdir = os.path.join(os.path.dirname(args.data), 'ualr_pair')
    if os.path.isdir(pdir):
        pz_all, pred_all, amp_all, r_all, conf_all = [], [], [], [], []
        for fn in sorted(os.listdir(pdir)):
            if not fn.endswith('.bdat'):
                continue
            with open(os.path.join(pdir, fn), 'rb') as f:
                b = f.read()
            n = 176 * 144
            z = np.frombuffer(b, '<f4', n, 0).reshape(144, 176).astype(float)
            x = np.frombuffer(b, '<f4', n, 4 * n).reshape(144, 176).astype(float)
            y = np.frombuffer(b, '<f4', n, 8 * n).reshape(144, 176).astype(float)
            a = np.frombuffer(b, '<u2', n, 12 * n).reshape(144, 176).astype(float)
            c = np.frombuffer(b, '<u2', n, 14 * n).reshape(144, 176).astype(float)
            r = np.sqrt(x * x + y * y + z * z)
            k = 5
            W = sliding_window_view(np.pad(z, 2, mode='edge'), (k, k)).reshape(144, 176, k * k)
            uu, vv = np.meshgrid(np.arange(k) - 2, np.arange(k) - 2, indexing='ij')
            M = np.c_[np.ones(k * k), uu.ravel(), vv.ravel()]
            res = W - (W @ np.linalg.pinv(M).T) @ M.T
            loc = res.std(-1) * np.sqrt(k * k / (k * k - 3.0))
            ok = (loc < 0.1) & (a > 0) & (a < 32768) & (z > 0.3)
            pz_all.append(loc[ok]); amp_all.append(a[ok]); r_all.append(r[ok]); conf_all.append(c[ok] / 65535.0)
        loc = np.concatenate(pz_all); a = np.concatenate(amp_all); r = np.concatenate(r_all); c = np.concatenate(conf_all)
        grey = a * (r / 2.0) ** 2
        pred = sigma_z(zp, grey, r)
        rows = []
        say('other camera (ualr_pair, 2 single frames, amplitude taken as raw: A = amp * (r/2)^2): '
            'predicted sigma_z / local 5x5 plane-fit spread (an upper bound: includes surface relief)')
        for lo, hi in ((300, 600), (600, 1200), (1200, 2400), (2400, 4800), (4800, 9600), (9600, 20000)):
            m = (a >= lo) & (a < hi)
            if m.sum() < 50:
                continue
            rw = dict(amp_lo=lo, amp_hi=hi, pixels=int(m.sum()), observed=float(np.median(loc[m])),
                      predicted=float(np.median(pred[m])), conf_observed=float(np.mean(c[m])),
                      conf_predicted=float(np.mean(1.0 / (1.0 + (pred[m] / s50) ** mexp))))
            rw['ratio'] = rw['predicted'] / rw['observed']
            rows.append(rw)
            say('   amp %5d-%5d  n=%5d  observed %.4f  predicted %.4f  ratio %.2f   confidence observed %.3f predicted %.3f' %
                (lo, hi, rw['pixels'], rw['observed'], rw['predicted'], rw['ratio'], rw['conf_observed'], rw['conf_predicted']))
        m13 = (r >= 1.0) & (r <= 3.0)
        pair = dict(check=rows, median_ratio=float(np.median([rw['ratio'] for rw in rows])),
                    raw_amp_percentiles_5_25_50_75_95_at_1_to_3m=[float(v) for v in np.percentile(a[m13], [5, 25, 50, 75, 95])],
                    grey_amp_percentiles_5_25_50_75_95_at_1_to_3m=[float(v) for v in np.percentile(grey[m13], [5, 25, 50, 75, 95])])
        say('   median ratio %.2f; its raw amplitude at 1-3 m (5,25,50,75,95 %%): %s, as grey A: %s' %
            (pair['median_ratio'], np.round(pair['raw_amp_percentiles_5_25_50_75_95_at_1_to_3m']),
             np.round(pair['grey_amp_percentiles_5_25_50_75_95_at_1_to_3m'])))

    model = {
        'format': 'tofmosaic-heldout-noise',
        'version': 1,
        'source': ('fitted by tools/heldout/noise_model.py on ../shared/data/sr4000/ualr_translation/Y1 '
                   '(4 static frames, MESA text export, 30 MHz) only; Y2 is the held-out check below. '
                   'A = amplitude as that export reports it (distance-compensated, see amplitude_units); '
                   'r = range |(x,y,z)| in metres.'),
        'depth_sigma': {'model': 'sigma_z = sqrt(a^2 + (b * r^p / A^q)^2) [m]',
                        'a': zp[0], 'b': zp[1], 'p': zp[2], 'q': zp[3],
                        'fit_rms_log': float(zrms),
                        'alternatives_rms_log': {k: float(v[1]) for k, v in fits.items()},
                        'check_Y1_fit': z_y1, 'check_Y2_heldout': z_y2,
                        'median_ratio_Y1': z_y1_med, 'median_ratio_Y2': z_y2_med},
        'amplitude_sigma': {'model': 'sigma_A = e0 * r^e1 * A^e2 [raw]', 'e0': ep[0], 'e1': ep[1], 'e2': ep[2],
                            'check_Y2_heldout': a_y2, 'median_ratio_Y1': a_y1_med, 'median_ratio_Y2': a_y2_med},
        'confidence': {'model': 'conf = 1 / (1 + (sigma_z / s50)^m) of full scale (0..7 in the export, '
                                '0..65535 in the product\'s 16-bit PNG)',
                       's50': s50, 'm': mexp, 'frame_sd': conf_sd,
                       'check_Y2_heldout': c_y2, 'mae_Y1': c_y1_mae, 'mae_Y2': c_y2_mae},
        'amplitude_units': {'floor_loglog_slope': slope,
                            'note': ('the export\'s amplitude on a uniform floor goes as cos(incidence) * r^%.2f, '
                                     'not r^-2: it is distance-compensated ("grey"). The simulation writes raw '
                                     'amplitude (cos/r^2 light, as the product\'s camera path reports it without '
                                     'AM_CONV_GRAY) and evaluates the models at A = raw * (r / r_ref)^2.' % slope),
                            'r_ref_m': 2.0},
        'amplitude_scale': {'percentiles_5_25_50_75_95_at_1_to_3m': scale,
                            'note': ('grey amplitude of the ualr_translation camera (Y1, Y2) at 1-3 m. The other '
                                     'real camera (ualr_pair, raw amplitude) reads about 3.5 x more at 1-3 m as grey '
                                     'amplitude (other_camera_check_ualr_pair); the generator\'s scale K '
                                     '(make_scans.py SENSOR) puts its grey amplitude at 1-3 m near that camera\'s '
                                     'median (~1400), so that its noise at 1.3 m on a white wall is ~5 mm, as MESA '
                                     'states for the SR4000 (ARCHITECTURE.md), instead of the noisier Y camera\'s ~13 mm')},
        'real_frame_stats': real_stats,
        'other_camera_check_ualr_pair': pair,
        'selection': 'z > 0.3 m in every frame, r < 4.85 m, mean A >= 30, no A = 0, 3x3 z span < 0.15 m; '
                     'bins of log A x 0.5 m range with >= 30 pixels; sigma = median(std of 4) / 0.8881',
    }
    tmp = args.out + '.tmp'
    with open(tmp, 'w') as f:
        json.dump(model, f, indent=1)
        f.write('\n')
    os.replace(tmp, args.out)
    say('wrote %s' % args.out)
    return 0


if __name__ == '__main__':
    sys.exit(main())

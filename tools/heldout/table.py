#!/usr/bin/python3
"""table.py - the bench-heldout table from evaluate.py's JSON files, with
ARCHITECTURE.md's targets ("The targets": accuracy on simulated data no parameter was
tuned on) checked per scan and run.

    tools/heldout/table.py [--title T] [--json OUT] RESULT.json...

Targets (per scan and run):
  pair-med    per-pair median <= 0.05 deg / 2 mm (8x10, 24x15, 36x10),
              <= 0.1 deg / 3 mm (12x30 and plain/low-texture walls)
  pair-worst  no pair worse than 0.3 deg / 10 mm
  abs         full turns: every frame <= 0.25 deg / 5 mm from the truth
              uncalibrated, <= 0.1 deg / 3 mm calibrated
  <=prior     calibrated runs: pair median and worst no worse than the
              calibrated prior alone's
  plain-cal   plain walls, calibrated: pair median <= 0.1 deg / 1 mm (the
              brief's figure for this bench)
  mosaic      mosaic point-to-surface RMS <= 0.6 x one frame's
  silent      0 bad poses (> 0.5 deg or 20 mm) without a flag
Below each row: the targets, and the pairs worse than 0.3 deg / 10 mm as
"from-to deg/mm" (F: flagged by the registration).
"""
import argparse
import json
import sys


def scan_class(name):
    n = name.lower()
    if 'plain' in n or 'lowtex' in n:
        return 'plain'
    if '12x30' in n or 'sparse' in n:
        return 'sparse'
    return 'dense'


def check2(val_deg, val_mm, lim_deg, lim_mm):
    if val_deg is None or val_mm is None:
        return 'missed (no value)'
    miss = []
    if val_deg > lim_deg:
        miss.append('%.3f deg' % (val_deg - lim_deg))
    if val_mm > lim_mm:
        miss.append('%.1f mm' % (val_mm - lim_mm))
    return 'met' if not miss else 'missed by ' + ', '.join(miss)


def targets(r):
    cal = r.get('run') == 'cal'
    cls = scan_class(r['scan'])
    p = r['pairs']
    out = []
    lim = (0.05, 2.0) if cls == 'dense' else (0.1, 3.0)
    if p.get('missing'):
        out.append(('pair-med', 'missed (%d pairs missing)' % p['missing']))
    else:
        out.append(('pair-med<=%g/%g' % lim, check2(p.get('rot_median_deg'), p.get('trans_median_mm'), *lim)))
    out.append(('pair-worst<=0.3/10', check2(p.get('rot_worst_deg'), p.get('trans_worst_mm'), 0.3, 10.0)))
    if r.get('full_turn'):
        a = r.get('absolute', {})
        lim = (0.1, 3.0) if cal else (0.25, 5.0)
        out.append(('abs<=%g/%g' % lim, check2(a.get('rot_worst_deg'), a.get('trans_worst_mm'), *lim)))
    if cal and 'prior_calibrated' in r:
        c = r['prior_calibrated']
        m1 = check2(p.get('rot_median_deg'), p.get('trans_median_mm'), c['rot_median_deg'], c['trans_median_mm'])
        m2 = check2(p.get('rot_worst_deg'), p.get('trans_worst_mm'), c['rot_worst_deg'], c['trans_worst_mm'])
        if m1 == 'met' and m2 == 'met':
            out.append(('<=prior', 'met'))
        else:
            out.append(('<=prior', '; '.join(s for s in ('median ' + m1 if m1 != 'met' else '',
                                                          'worst ' + m2 if m2 != 'met' else '') if s)))
    if cal and cls == 'plain':
        out.append(('plain-cal<=0.1/1', check2(p.get('rot_median_deg'), p.get('trans_median_mm'), 0.1, 1.0)))
    ratio = r.get('mosaic', {}).get('ratio')
    if ratio is None:
        out.append(('mosaic<=0.6', 'n/a'))
    else:
        out.append(('mosaic<=0.6', 'met' if ratio <= 0.6 else 'missed by %.2f' % (ratio - 0.6)))
    out.append(('silent=0', 'met' if r['silent_bad'] == 0 else 'missed by %d' % r['silent_bad']))
    return out


def f(x, spec):
    return '-' if x is None else spec % x


def row(r):
    p = r['pairs']
    a = r.get('absolute')
    pr = r.get('prior_calibrated') if r.get('run') == 'cal' else r.get('prior_bare')
    cols = [
        '%-16s' % r['scan'], '%-5s' % r.get('run', ''),
        '%6s (%5s)' % (f(p.get('rot_median_deg'), '%.3f'), f(p.get('rot_worst_deg'), '%.2f')),
        '%5s (%5s)' % (f(p.get('trans_median_mm'), '%.1f'), f(p.get('trans_worst_mm'), '%.1f')),
        ('%6s (%5s)' % (f(a.get('rot_median_deg'), '%.3f'), f(a.get('rot_worst_deg'), '%.2f'))) if a else '%14s' % '-',
        ('%5s (%5s)' % (f(a.get('trans_median_mm'), '%.1f'), f(a.get('trans_worst_mm'), '%.1f'))) if a else '%13s' % '-',
        '%s %6s (%5s) %5s (%5s)' % ('cal ' if r.get('run') == 'cal' else 'bare', f(pr.get('rot_median_deg'), '%.3f'),
                                   f(pr.get('rot_worst_deg'), '%.2f'), f(pr.get('trans_median_mm'), '%.1f'),
                                   f(pr.get('trans_worst_mm'), '%.1f')) if pr else '-',
        '%6s' % f(r.get('mosaic', {}).get('ratio'), '%.2f'),
        '%2d/%-2d' % (r['flagged_pairs'], r['pairs']['n']),
        '%3d' % r['silent_bad'],
        '%6s' % f(r.get('process_s'), '%.2f'),
    ]
    return ' '.join(cols)


HEADER = ('%-16s %-5s %14s %13s %14s %13s %-36s %6s %5s %3s %6s' %
          ('scan', 'run', 'pair deg', 'pair mm', 'abs deg', 'abs mm', 'prior alone: pair deg, mm', 'mosaic',
           'flag', 'sil', 'proc s'))
SUB = ('%-16s %-5s %14s %13s %14s %13s %-36s %6s %5s %3s %6s' %
       ('', '', 'med (worst)', 'med (worst)', 'med (worst)', 'med (worst)', '     med (worst)   med (worst)', 'ratio',
        'pairs', 'bad', ''))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument('--title', default='')
    ap.add_argument('--json')
    ap.add_argument('results', nargs='+')
    args = ap.parse_args()
    rs = []
    for p in args.results:
        with open(p) as fh:
            rs.append(json.load(fh))
    if args.title:
        print('== ' + args.title)
    print(HEADER)
    print(SUB)
    summary = []
    for r in rs:
        print(row(r))
        t = targets(r)
        print('%-23s targets: %s' % ('', '; '.join('%s %s' % kv for kv in t)))
        worse = r.get('pairs_worse_than_0.3deg_10mm', [])
        if worse:
            print('%-23s pairs > 0.3 deg / 10 mm: %s' % ('', ', '.join(
                '%d-%d %s/%s%s' % (w['pair'][0], w['pair'][1], f(w['rot_deg'], '%.2f'), f(w['trans_mm'], '%.1f'),
                                   ' F' if w['flagged'] else '') for w in worse)))
        summary.append(dict(scan=r['scan'], run=r.get('run'), targets=dict(t)))
    met = sum(1 for s in summary for v in s['targets'].values() if v == 'met')
    total = sum(1 for s in summary for v in s['targets'].values() if v != 'n/a')
    print('targets met: %d of %d' % (met, total))
    if args.json:
        with open(args.json, 'w') as fh:
            json.dump(dict(title=args.title, rows=summary, results=rs), fh, indent=1)
            fh.write('\n')
    return 0


if __name__ == '__main__':
    sys.exit(main())

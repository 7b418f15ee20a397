#!/bin/bash
# The amd64 package where a box meets it: built by dpkg-buildpackage from a
# clean export of HEAD, checked by lintian (no errors), installed by apt into
# a fresh Debian 12 root (debootstrap minbase, as ../shared/tools/fresh-debian
# makes one; apt brings the dependencies from Debian), then:
#   - the files are there, the user exists, the unit is enabled and
#     `systemd-analyze verify` passes on it;
#   - `tofmosaic selftest` passes with the installed config;
#   - a purge removes every file of the package and the command key the box
#     made, and keeps the operator's scans.
# Not part of `make check` (it needs root, debootstrap's archive and ~8 min);
# .ci/run runs it after. Usage: tests/package/install_fresh_root.sh [OUTDIR]
set -euo pipefail
cd "$(dirname "$0")/../.."
. tests/package/fresh_root.bash
out=$(realpath -m "${1:-build/package}")
need_root install_fresh_root
host_packages debhelper lintian debootstrap

# --- build ------------------------------------------------------------------
rm -rf "$out" && mkdir -p "$out/src"
git archive HEAD | tar -x -C "$out/src"
(cd "$out/src" && dpkg-buildpackage -b -us -uc -j"$(nproc)") >"$out/build.log" 2>&1 ||
  { tail -40 "$out/build.log"; fail "dpkg-buildpackage"; }
deb=$(ls "$out"/tofmosaic_*_amd64.deb)
lintian --fail-on error "$deb" >"$out/lintian.log" 2>&1 || { cat "$out/lintian.log"; fail "lintian reports errors"; }
ok "built $(basename "$deb"); lintian: $(grep -c '^E:' "$out/lintian.log" || true) errors, $(grep -c '^W:' "$out/lintian.log" || true) warnings"

# --- a fresh root -------------------------------------------------------------
root_unpack "$(base_root_tar)" || fail "no fresh root"
cp "$deb" "$R/tmp/"

in_root apt-get update -qq >"$out/apt.log" 2>&1 || { tail "$out/apt.log"; fail "apt-get update in the root"; }
in_root apt-get install -y -qq "/tmp/$(basename "$deb")" >>"$out/apt.log" 2>&1 ||
  { tail -30 "$out/apt.log"; fail "apt-get install of the package"; }
in_root dpkg -L tofmosaic >"$out/files.txt"
for f in /usr/bin/tofmosaicd /usr/bin/tofmosaic /etc/tofmosaic/tofmosaic.conf /lib/systemd/system/tofmosaicd.service \
         /usr/lib/sysusers.d/tofmosaic.conf /usr/lib/udev/rules.d/70-tofmosaic.rules /usr/lib/sysctl.d/60-tofmosaic-lcm.conf; do
  [ -e "$R$f" ] || fail "$f not installed"
done
in_root dpkg-query -W -f='${Conffiles}\n' tofmosaic | grep -q '/etc/tofmosaic/tofmosaic.conf' || fail "the config is no conffile"
in_root getent passwd tofmosaic | grep -q ':/usr/sbin/nologin$' || fail "no tofmosaic user"
in_root id -nG tofmosaic | grep -qw dialout || fail "tofmosaic is not in dialout: $(in_root id -nG tofmosaic)"
[ "$(in_root systemctl is-enabled tofmosaicd.service 2>&1)" = enabled ] ||
  fail "the unit is not enabled: $(in_root systemctl is-enabled tofmosaicd.service 2>&1)"
in_root systemd-analyze verify /lib/systemd/system/tofmosaicd.service >"$out/verify.log" 2>&1 ||
  { cat "$out/verify.log"; fail "systemd-analyze verify on the installed unit"; }
ok "apt installed it into a fresh root: $(grep -c . "$out/files.txt") paths, user tofmosaic, unit enabled, systemd-analyze verify passes"

in_root tofmosaic selftest >"$out/selftest.log" 2>&1 || { cat "$out/selftest.log"; fail "tofmosaic selftest with the installed config"; }
grep -q "config /etc/tofmosaic/tofmosaic.conf" "$out/selftest.log" || { cat "$out/selftest.log"; fail "selftest did not read the installed config"; }
ok "tofmosaic selftest with the installed config: $(tail -1 "$out/selftest.log")"

# the E57 export's installed half: the tool finds its helpers in /usr/lib/tofmosaic
# (the pinned libraries themselves come from PyPI, which this root cannot reach)
in_root tofmosaic-e57 --help >"$out/e57.log" 2>&1 && grep -q "ASTM E57" "$out/e57.log" ||
  { cat "$out/e57.log"; fail "tofmosaic-e57 --help"; }
for f in /usr/lib/tofmosaic/py-venv /usr/lib/tofmosaic/e57_write.py /usr/lib/tofmosaic/e57-requirements.txt; do
  [ -e "$R$f" ] || fail "$f not installed"
done
! in_root tofmosaic-e57 /nowhere >"$out/e57.log" 2>&1 && grep -q "not a scan directory" "$out/e57.log" ||
  { cat "$out/e57.log"; fail "tofmosaic-e57 on a non-scan directory"; }
in_root tofmosaic export --help | grep -q "export --points" || fail "tofmosaic export --help"
ok "tofmosaic-e57 and export installed: $(head -1 "$out/e57.log")"

# --- purge ---------------------------------------------------------------------
in_root tofmosaic keygen >"$out/keygen.log" 2>&1 || { cat "$out/keygen.log"; fail "keygen"; }
[ -f "$R/etc/tofmosaic/command.key" ] || fail "keygen made no key"
mkdir -p "$R/var/lib/tofmosaic/scans/20261225-000000"
echo '{"format": "tofmosaic-scan"}' >"$R/var/lib/tofmosaic/scans/20261225-000000/scan.json"
in_root apt-get purge -y -qq tofmosaic >>"$out/apt.log" 2>&1 || { tail -20 "$out/apt.log"; fail "apt-get purge"; }
left=
while read -r f; do
  [ -d "$R$f" ] && continue   # directories other packages share (/usr/bin, ...)
  [ -e "$R$f" ] || [ -L "$R$f" ] && left="$left $f"
done <"$out/files.txt"
[ -z "$left" ] || fail "the purge left:$left"
[ ! -e "$R/etc/tofmosaic" ] || fail "the purge left /etc/tofmosaic: $(ls -A "$R/etc/tofmosaic")"
[ -f "$R/var/lib/tofmosaic/scans/20261225-000000/scan.json" ] || fail "the purge removed a scan"
ok "a purge leaves no file of the package, removes the command key, keeps the scans"

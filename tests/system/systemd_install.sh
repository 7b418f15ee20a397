#!/bin/bash
# `make install` into a temporary DESTDIR (PREFIX=/usr, the box's layout):
# the file list and modes; the installed binary and config work together;
# `systemd-analyze verify` passes on the installed unit in that root (and
# fails when its ExecStart is missing, so it really looks); the security
# score is the one the unit's comment states, at most 1.2; the sandbox's
# runtime premises hold (a scan under /proc with pids only, ProcSubset=pid;
# a group-only device node opened inside a user namespace, PrivateUsers=);
# systemd-sysusers
# makes the user in the device groups; the udev rule names the camera the
# config does; `make uninstall` keeps the operator's config. No running
# systemd is needed: everything is offline, against the root.
. "$(dirname "$0")/lib.bash"; netns_reexec "$@"
command -v systemd-analyze >/dev/null || fail "no systemd-analyze (tools/install-deps installs systemd)"

R=$T/root
mk() { # make in this tree for BUILD's binaries; never rebuilds what is there
  local san=; case $BUILD in *san) san=SANITIZE=1 ;; esac
  env -u MAKEFLAGS -u MFLAGS -u MAKELEVEL make --no-print-directory -s O="$BUILD" $san PREFIX=/usr DESTDIR="$R" "$@"
}
mk install >"$T/install.log" 2>&1 || { cat "$T/install.log"; fail "make install"; }

# --- what is where, with which mode ----------------------------------------
cat >"$T/want" <<'EOF'
755 /usr/bin/tofmosaic
755 /usr/bin/tofmosaicd
755 /usr/bin/tofmosaic-e57
755 /usr/lib/tofmosaic/py-venv
644 /usr/lib/tofmosaic/e57_write.py
644 /usr/lib/tofmosaic/e57-requirements.txt
644 /etc/tofmosaic/demo.conf
644 /etc/tofmosaic/tofmosaic.conf
644 /usr/lib/systemd/system/tofmosaicd.service
644 /usr/lib/udev/rules.d/70-tofmosaic.rules
644 /usr/lib/sysctl.d/60-tofmosaic-lcm.conf
644 /usr/lib/sysusers.d/tofmosaic.conf
EOF
(cd "$R" && find . ! -type d -printf '%m /%P\n') | sort -k2 >"$T/have"
sort -k2 "$T/want" | diff -u - "$T/have" || fail "installed files differ from the list"
ok "make install: $(wc -l <"$T/have") files with their modes"

unit=$R/usr/lib/systemd/system/tofmosaicd.service
grep -qx 'ExecStart=/usr/bin/tofmosaicd --config /etc/tofmosaic/tofmosaic.conf' "$unit" || fail "ExecStart: $(grep ExecStart "$unit")"
grep -qx 'StateDirectory=tofmosaic' "$unit" || fail "no StateDirectory=tofmosaic"
# the daemon writes under the StateDirectory: [store] root's default is there
"$R/usr/bin/tofmosaicd" --config "$R/etc/tofmosaic/tofmosaic.conf" --print-config >"$T/conf.txt" \
  || fail "the installed daemon does not take the installed config"
grep -qx 'root = /var/lib/tofmosaic/scans' "$T/conf.txt" || fail "store root: $(grep '^root' "$T/conf.txt")"
ok "installed unit runs $(grep -o '/usr/bin/tofmosaicd.*' "$unit"); scans go to /var/lib/tofmosaic/scans"

# --- systemd-analyze verify, in the root as a box would have it -------------
# The box has systemd's own units (sysinit.target, network-online.target,
# ...) and /bin/sh (ExecReload=); the DESTDIR has only what make installed.
S=$T/sysroot
cp -a "$R" "$S"
mkdir -p "$S/usr/lib/systemd" "$S/bin"
cp -a /usr/lib/systemd/system "$S/usr/lib/systemd/"
cp -L /bin/sh "$S/bin/sh"   # dash, not the symlink to it
systemd-analyze verify --man=no --root="$S" tofmosaicd.service >"$T/verify.log" 2>&1 || { cat "$T/verify.log"; fail "systemd-analyze verify"; }
[ ! -s "$T/verify.log" ] || { cat "$T/verify.log"; fail "systemd-analyze verify warns"; }
mv "$S/usr/bin/tofmosaicd" "$S/usr/bin/tofmosaicd.away"
if systemd-analyze verify --man=no --root="$S" tofmosaicd.service >"$T/verify2.log" 2>&1; then
  fail "verify passed without the ExecStart binary"
fi
grep -q "/usr/bin/tofmosaicd is not executable" "$T/verify2.log" || { cat "$T/verify2.log"; fail "verify did not name the binary"; }
mv "$S/usr/bin/tofmosaicd.away" "$S/usr/bin/tofmosaicd"
ok "systemd-analyze verify --root: clean; without the binary it says '$(head -1 "$T/verify2.log")'"

# --- the security score, as the unit's comment states it --------------------
systemd-analyze security --offline=yes --root="$S" tofmosaicd.service >"$T/security.txt" 2>&1 \
  || { cat "$T/security.txt"; fail "systemd-analyze security --offline=yes"; }
grep '✗' "$T/security.txt" | sed 's/  */ /g; s/^/  /'
score=$(sed -n 's/.*Overall exposure level for tofmosaicd.service: \([0-9.]*\).*/\1/p' "$T/security.txt")
[ -n "$score" ] || { cat "$T/security.txt"; fail "no score"; }
echo "systemd-analyze security --offline=yes: $score ($(systemd-analyze --version | head -1))"
awk -v s="$score" 'BEGIN { exit !(s <= 1.2) }' || fail "exposure $score is above 1.2"
grep -q "Debian 12): $score OK" "$unit" || fail "the unit's comment does not state the score $score: $(grep -m1 'Debian 12)' "$unit")"
ok "security: exposure $score, as the unit says"

# --- what ProcSubset= and PrivateUsers= take away, the daemon does without ---
grep -qx 'ProcSubset=pid' "$unit" && grep -qx 'PrivateUsers=yes' "$unit" || fail "ProcSubset=pid or PrivateUsers=yes gone"
# both need namespaces of their own (a mount and pid one, a user one)
premise_skip=
prop=$(mountns_propagation)
if [ -z "$prop" ]; then
  premise_skip="no mount namespace of its own here (unshare -m failed: needs CAP_SYS_ADMIN; or its mounts would reach this namespace); the ProcSubset=pid premise did not run"
  echo "not run: $premise_skip"
else
  make_config "$T/proc.conf"
  unshare -m -p -f --propagation "$prop" sh -c 'mount -t proc -o subset=pid proc /proc &&
    [ ! -e /proc/cpuinfo ] && exec "$1" --config "$2" --scan-once' sh "$DAEMON" "$T/proc.conf" >"$T/proc.out" 2>"$T/proc.log" \
    || { cat "$T/proc.log"; fail "a scan with /proc holding pids only (ProcSubset=pid)"; }
  "$CLI" info "$(cat "$T/proc.out")" >/dev/null || fail "the ProcSubset=pid scan is not whole"
  ok "a scan under /proc with pids only (ProcSubset=pid)"
fi
# The kernel gives no user namespace to a chrooted caller (unshare(2): EPERM
# where the root directory is not its mount namespace's), so in a chroot
# (the fresh-root check) this premise cannot run, and says so.
if ! unshare -U true 2>/dev/null; then
  premise_skip="${premise_skip:+$premise_skip; }no user namespace here (unshare -U failed: a chroot, whose caller the kernel refuses one, or user namespaces disabled); the PrivateUsers= premise did not run"
  echo "not run: $premise_skip"
else
  dev=$(mktemp /tmp/tofmosaic-node.XXXXXX); cleanup_hooks+=("rm -f '$dev'")  # $T is 0700
  chgrp dialout "$dev"; chmod 0660 "$dev"
  setpriv --reuid=65534 --regid=65534 --groups="$(getent group dialout | cut -d: -f3)" \
    unshare -U --map-user=65534 --map-group=65534 sh -c 'echo x >>"$1"' sh "$dev" 2>"$T/userns.log" \
    || { cat "$T/userns.log"; fail "a supplementary group's file cannot be written inside a user namespace"; }
  [ "$(cat "$dev")" = x ] || fail "the write from a user namespace did not reach $dev"
  ok "a dialout-only node written from a user namespace (PrivateUsers=yes keeps supplementary groups)"
fi

# --- the user and its groups -------------------------------------------------
systemd-sysusers --root="$S" "$S/usr/lib/sysusers.d/tofmosaic.conf" >"$T/sysusers.log" 2>&1 \
  || { cat "$T/sysusers.log"; fail "systemd-sysusers"; }
grep -q '^tofmosaic:x:[0-9]*:[0-9]*:.*:/usr/sbin/nologin$' "$S/etc/passwd" || fail "no tofmosaic user: $(cat "$S/etc/passwd")"
for g in dialout gpio; do
  grep -Eq "^$g:x:[0-9]+:(.*,)?tofmosaic(,|$)" "$S/etc/group" || fail "tofmosaic is not in group $g: $(cat "$S/etc/group")"
done
grep -q '^tofmosaic:x:' "$S/etc/group" || fail "no tofmosaic group"
ok "systemd-sysusers: user tofmosaic (no login) in tofmosaic, dialout, gpio"

# --- udev: the camera the config names; sysctl: keys this kernel has ---------
rules=$R/usr/lib/udev/rules.d/70-tofmosaic.rules
vid=$("$R/usr/bin/tofmosaicd" --print-default-config | sed -n 's/^vendor = 0x//p')
pid=$("$R/usr/bin/tofmosaicd" --print-default-config | sed -n 's/^product = 0x//p')
grep -q "ATTR{idVendor}==\"$vid\", ATTR{idProduct}==\"$pid\", \\\\" "$rules" || fail "the udev rule does not match [usb] $vid:$pid"
grep -q 'KERNEL=="gpiochip\[0-9\]\*", GROUP="tofmosaic", MODE="0660"' "$rules" || fail "no gpiochip rule"
while IFS='= ' read -r key val; do
  case $key in ''|'#'*) continue ;; esac
  [ -e "/proc/sys/${key//.//}" ] || fail "sysctl $key: no such key in this kernel"
  [ "$val" -ge 2097152 ] || fail "sysctl $key = $val, below LCM's 2 MB"
done <"$R/usr/lib/sysctl.d/60-tofmosaic-lcm.conf"
ok "udev rule for $vid:$pid and the gpiochips; sysctl $(grep -c '^net' "$R/usr/lib/sysctl.d/60-tofmosaic-lcm.conf") keys ≥ 2 MB"

# --- a second install keeps the operator's config; uninstall leaves it -------
echo "# the operator's" >>"$R/etc/tofmosaic/tofmosaic.conf"
mk install >"$T/install2.log" 2>&1 || { cat "$T/install2.log"; fail "make install again"; }
tail -1 "$R/etc/tofmosaic/tofmosaic.conf" | grep -q "the operator's" || fail "the operator's config was overwritten"
cmp -s conf/tofmosaic.conf "$R/etc/tofmosaic/tofmosaic.conf.new" || fail "no tofmosaic.conf.new beside it"
grep -q "kept $R/etc/tofmosaic/tofmosaic.conf" "$T/install2.log" || fail "install did not say it kept the config"
mk uninstall >"$T/uninstall.log" 2>&1 || { cat "$T/uninstall.log"; fail "make uninstall"; }
left=$(cd "$R" && find . ! -type d -printf '/%P\n' | sort | tr '\n' ' ')
[ "$left" = "/etc/tofmosaic/demo.conf /etc/tofmosaic/tofmosaic.conf /etc/tofmosaic/tofmosaic.conf.new " ] \
  || fail "after uninstall: $left"
ok "reinstall keeps the edited config (new one as .new); uninstall leaves only $left"
if [ -n "$premise_skip" ]; then echo "SKIP: $premise_skip; every other check passed"; exit 77; fi

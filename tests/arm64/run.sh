#!/bin/bash
# The arm64 package for the Raspberry Pi boxes, built and tested on an amd64
# machine, inside a fresh Debian 12 root (tests/package/fresh_root.bash) so
# that the host keeps its own architecture and libraries:
#   - the root gets the arm64 architecture, Debian's cross toolchain
#     (crossbuild-essential-arm64), the arm64 -dev packages (multiarch) and
#     qemu-user-static; the prepared root is kept as a tarball in
#     FRESH_CACHE, keyed by the package list, so later runs skip apt;
#   - `dpkg-buildpackage -b -aarm64` builds tofmosaic_VERSION_arm64.deb
#     from a clean export of HEAD; its programs are checked to be aarch64
#     ELF, lintian reports no errors;
#   - the unit tests, cross-built in the same tree against the same arm64
#     libraries, run under qemu-aarch64-static, each cmocka case counted;
#     they start native tools (sh, socat, Python's drive emulator) as they
#     do on a box, which the kernel runs directly.
#
# Debian 12's LCM packages are not multiarch: liblcm-dev:arm64 needs
# liblcm-bin:arm64, which cannot sit beside the amd64 lcm-gen, so the root
# holds the arm64 lcm-gen and runs it under qemu (LCM_GEN), and
# dpkg-buildpackage is told not to check Build-Depends (-d), which name the
# native liblcm-bin. What the package depends on is still worked out by
# dpkg-shlibdeps from the arm64 libraries it links.
#
# Not part of `make check` (root, ~400 MB of packages the first time, a
# cross build); `make check-arm64` runs it and .ci/run runs that. Usage:
#   tests/arm64/run.sh [OUTDIR]
set -euo pipefail
cd "$(dirname "$0")/../.."
. tests/package/fresh_root.bash
out=$(realpath -m "${1:-build/arm64}")
need_root arm64/run
t0=$SECONDS
took() { echo "$((SECONDS - t0)) s"; }
host_packages debootstrap lintian

# what the root needs: native tools, and the project's libraries for arm64
# (the Build-Depends of debian/control, cmocka for the tests)
NATIVE="build-essential crossbuild-essential-arm64 debhelper dpkg-dev qemu-user-static
        libeigen3-dev python3 python3-pymodbus python3-serial python3-serial-asyncio socat"
ARM64="pkg-config liblcm-dev libglib2.0-dev libinih-dev libjansson-dev zlib1g-dev libpng-dev
       libsystemd-dev libusb-1.0-0-dev libssl-dev libopencv-core-dev libopencv-imgproc-dev
       libopencv-features2d-dev libgpiod-dev libmodbus-dev libcmocka-dev"
arm64_pkgs=$(for p in $ARM64; do printf '%s:arm64 ' "$p"; done)

key=$(printf '%s\n' "$NATIVE" "$arm64_pkgs" | sha256sum | cut -c1-16)
cross_tar=$fresh_cache/arm64-cross-$key.tar
rm -rf "$out" && mkdir -p "$out"
if [ ! -f "$cross_tar" ]; then
  root_unpack "$(base_root_tar)" || fail "no fresh root"
  {
    in_root dpkg --add-architecture arm64 &&
    in_root apt-get update -qq &&
    in_root apt-get install -y -qq --no-install-recommends $NATIVE $arm64_pkgs &&
    in_root apt-get clean
  } >"$out/apt.log" 2>&1 || { tail -30 "$out/apt.log"; fail "the cross root's packages"; }
  umount -l "$R/proc"
  tar -C "$R" -cf "$cross_tar.tmp" . && mv "$cross_tar.tmp" "$cross_tar"
  for f in "$fresh_cache"/arm64-cross-*.tar; do   # those of older package lists
    [ "$f" = "$cross_tar" ] || rm -f "$f"
  done
  root_cleanup
  ok "the cross root: $(grep -c '^Unpacking\|^Setting up' "$out/apt.log" || true) apt steps, kept as $(basename "$cross_tar") ($(took))"
fi
root_unpack "$cross_tar" || fail "no cross root"
root_mount_dev || fail "cannot mount /dev in the root"   # the RTU tests' socat pseudo-terminals
mkdir -p "$R/src/tofmosaic"
git archive HEAD | tar -x -C "$R/src/tofmosaic"
# the real SR4000 recordings test_real_data reads (../shared beside the tree)
[ -d ../shared/data ] && mkdir -p "$R/src/shared" && cp -r ../shared/data "$R/src/shared/"

# --- the package -------------------------------------------------------------
lcm_gen="qemu-aarch64-static -L / /usr/bin/lcm-gen"
in_root sh -c "cd /src/tofmosaic && LCM_GEN='$lcm_gen' dpkg-buildpackage -b -aarm64 -d -us -uc -j$(nproc)" \
  >"$out/build.log" 2>&1 || { tail -40 "$out/build.log"; fail "dpkg-buildpackage -aarm64"; }
deb=$(ls "$R"/src/tofmosaic_*_arm64.deb) || fail "no arm64 .deb"
cp "$deb" "$out/"
deb=$out/$(basename "$deb")
[ "$(dpkg-deb -f "$deb" Architecture)" = arm64 ] || fail "the package says Architecture $(dpkg-deb -f "$deb" Architecture)"
mkdir -p "$out/unpacked" && dpkg-deb -x "$deb" "$out/unpacked"
for b in usr/bin/tofmosaicd usr/bin/tofmosaic; do
  # ELF, 64-bit, little-endian, e_machine 183 (EM_AARCH64)
  [ "$(od -An -tx1 -j0 -N6 "$out/unpacked/$b" | tr -d ' ')" = 7f454c460201 ] &&
    [ "$(od -An -tu2 -j18 -N2 "$out/unpacked/$b" | tr -d ' ')" = 183 ] || fail "$b is not an aarch64 program"
done
lintian --fail-on error "$deb" >"$out/lintian.log" 2>&1 || { cat "$out/lintian.log"; fail "lintian reports errors"; }
ok "built $(basename "$deb") ($(took)): aarch64 programs, Depends: $(dpkg-deb -f "$deb" Depends | cut -c1-120)...;" \
   "lintian: $(grep -c '^E:' "$out/lintian.log" || true) errors, $(grep -c '^W:' "$out/lintian.log" || true) warnings"

# --- the unit tests under qemu -------------------------------------------------
# the package's tree and flags, plus the tests
in_root sh -c "cd /src/tofmosaic && eval \"\$(dpkg-architecture -aarm64 -c dpkg-buildflags --export=sh)\" &&
  make -j$(nproc) CROSS_COMPILE=aarch64-linux-gnu- PKG_CONFIG=aarch64-linux-gnu-pkg-config \
    LCM_GEN='$lcm_gen' PREFIX=/usr SYSCONFDIR=/etc tests" >"$out/tests-build.log" 2>&1 ||
  { tail -40 "$out/tests-build.log"; fail "cross-building the unit tests"; }
passed=0 failed=0 skipped=0 bad=
mkdir -p "$out/logs"
for t in "$R"/src/tofmosaic/build/tests/test_*; do
  [ -x "$t" ] && [ -f "$t" ] || continue
  name=${t##*/}
  log=$out/logs/$name.log
  t1=$SECONDS
  in_root sh -c "cd /src/tofmosaic && CMOCKA_MESSAGE_OUTPUT=stdout timeout 1200 qemu-aarch64-static -L / build/tests/$name" \
    >"$log" 2>&1 && rc=0 || rc=$?
  np=$(sed -n 's/^\[  PASSED  \] \([0-9]*\) test.*/\1/p' "$log" | tail -n1)
  nf=$(sed -n 's/^\[  FAILED  \] \([0-9]*\) test.*/\1/p' "$log" | tail -n1)
  ns=$(sed -n 's/^\[  SKIPPED \] \([0-9]*\) test.*/\1/p' "$log" | tail -n1)
  np=${np:-0} nf=${nf:-0} ns=${ns:-0}
  [ $rc -ne 0 ] && [ "$nf" = 0 ] && nf=1   # a crash counts as a failure
  [ "$np$nf$ns" = 000 ] && nf=1             # so does a program that ran no test
  passed=$((passed + np)) failed=$((failed + nf)) skipped=$((skipped + ns))
  if [ "$nf" != 0 ] || [ "$ns" != 0 ]; then
    bad="$bad $name"; echo "  FAIL  $name ($nf failed, $ns skipped), see $log"; tail -15 "$log" | sed 's/^/        | /'
  else
    echo "  PASS  $name ($np) $((SECONDS - t1)) s"
  fi
done
echo "arm64 unit tests under qemu: $passed passed, $failed failed, $skipped skipped ($(took))"
# everything a test needs is in the root: a skip is a failure here, as in CI
[ "$failed" = 0 ] && [ "$skipped" = 0 ] && [ "$passed" -gt 0 ] || fail "arm64 unit tests:$bad"
ok "the arm64 package and its unit tests ($(took))"

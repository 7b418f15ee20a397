# fresh_root.bash - a fresh Debian 12 root, as ../shared/tools/fresh-debian
# makes one, for the package checks (install_fresh_root.sh, arm64/run.sh).
# Source it; the checks that use it need root.
#
#   need_root NAME           stop unless root, naming the check
#   host_packages PKG...     install on this machine those of PKG missing
#   fail MSG / ok MSG        a check's lines
#   base_root_tar            the path of a tarball of a debootstrap minbase
#                            root (made once, kept in FRESH_CACHE)
#   root_unpack TAR          a new root from TAR in a temporary directory,
#                            proc mounted, resolv.conf copied; sets R and
#                            removes it all on exit
#   root_mount_dev           the host's /dev inside it too (pseudo-terminals for
#                            socat), as a slave mount: nothing done inside
#                            reaches the host
#   in_root CMD...           CMD inside it, noninteractive, LC_ALL=C

fresh_cache=${FRESH_CACHE:-$HOME/.cache/fresh-debian}

fail() { echo "FAIL: $*" >&2; exit 1; }
ok() { echo "ok: $*"; }
need_root() { [ "$(id -u)" = 0 ] || { echo "$1: needs root (chroot, mounts)" >&2; exit 2; }; }
host_packages() {
  local p
  for p in "$@"; do
    dpkg -s "$p" >/dev/null 2>&1 || apt-get install -y -qq "$p" >/dev/null || fail "cannot install $p"
  done
}

base_root_tar() {
  if [ ! -f "$fresh_cache/root.tar" ]; then
    mkdir -p "$fresh_cache" && rm -rf "$fresh_cache/build"
    debootstrap --variant=minbase --include=ca-certificates,git,make,sudo bookworm "$fresh_cache/build" \
      http://deb.debian.org/debian >"$fresh_cache/debootstrap.log" 2>&1 ||
      { echo "debootstrap failed, see $fresh_cache/debootstrap.log" >&2; return 1; }
    tar -C "$fresh_cache/build" -cf "$fresh_cache/root.tar" . && rm -rf "$fresh_cache/build"
  fi
  echo "$fresh_cache/root.tar"
}

root_cleanup() {
  [ -n "${R:-}" ] || return 0
  umount -R "$R/dev" 2>/dev/null || umount -l "$R/dev" 2>/dev/null || true
  umount -l "$R/proc" 2>/dev/null || true
  # never delete a tree while something is still mounted inside it
  if grep -q " $R/" /proc/self/mounts; then echo "fresh root: mounts remain under $R; left in place" >&2
  else rm -rf "$R"; fi
}

root_unpack() {
  R=$(mktemp -d -t tofmosaic-root.XXXXXX)
  trap root_cleanup EXIT
  tar -C "$R" -xf "$1"
  cp /etc/resolv.conf "$R/etc/resolv.conf"
  mount -t proc proc "$R/proc"
}

root_mount_dev() {
  mount --rbind /dev "$R/dev" && mount --make-rslave "$R/dev"
}

in_root() { chroot "$R" env DEBIAN_FRONTEND=noninteractive LC_ALL=C "$@"; }

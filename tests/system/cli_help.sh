#!/bin/bash
# Every subcommand answers --help (and -h) with its usage on stdout and exit
# 0, whatever it would otherwise need (a scan directory, a daemon); list,
# which only reads the disk, takes no --timeout.
. "$(dirname "$0")/lib.bash"

cmds=$("$CLI" --help | sed -n '/^Commands:/,/^$/p' | awk 'NR > 1 && NF { print $1 }')
[ -n "$cmds" ] || fail "tofmosaic --help lists no commands"
n=0
for c in $cmds; do
  for h in --help -h; do
    rc=0; "$CLI" "$c" "$h" >"$T/out" 2>"$T/err" || rc=$?
    [ $rc = 0 ] || fail "tofmosaic $c $h: exit $rc: $(cat "$T/err")"
    grep -q "^usage: tofmosaic $c" "$T/out" || fail "tofmosaic $c $h: no usage on stdout: $(cat "$T/out" "$T/err")"
  done
  n=$((n + 1))
done
[ $n -ge 13 ] || fail "only $n commands checked"
ok "$n commands answer --help and -h"

rc=0; "$CLI" list --timeout 3 >/dev/null 2>"$T/err" || rc=$?
[ $rc = 2 ] && grep -q "reads the disk" "$T/err" || fail "list --timeout: exit $rc: $(cat "$T/err")"
"$CLI" list --help | grep -q -- --timeout && fail "list's usage offers --timeout"
ok "list takes no --timeout"
rc=0; "$CLI" info --bogus >/dev/null 2>&1 || rc=$?
[ $rc = 2 ] || fail "info --bogus: exit $rc, not usage"
ok "an unknown option is still a usage error"

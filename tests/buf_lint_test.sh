#!/usr/bin/env bash
# CTest buf_lint_test: `buf lint` of the wire contract (proto/, configured by proto/buf.yaml), then
# proof that the check can fail: a copy of the module with a misnamed field must be refused.
# buf comes from $BUF, PATH, or the npm cache dir scripts/test.sh installs it into
# ($BUF_CACHE_DIR, default ~/.cache/mapalign/buf).
# Usage: buf_lint_test.sh REPO_ROOT WORK_DIR. Exit 0 pass, 1 fail, 77 skipped (no buf outside CI;
# with CI set that fails).
set -uo pipefail
root="${1:?usage: $0 REPO_ROOT WORK_DIR}"
work="${2:?usage: $0 REPO_ROOT WORK_DIR}"
fail() { echo "FAIL: $*" >&2; exit 1; }
buf="${BUF:-}"
if [ -z "$buf" ]; then
  for c in "$(command -v buf 2>/dev/null || true)" \
           "${BUF_CACHE_DIR:-$HOME/.cache/mapalign/buf}/node_modules/.bin/buf"; do
    if [ -n "$c" ] && [ -x "$c" ]; then buf="$c"; break; fi
  done
fi
if [ -z "$buf" ]; then
  msg="buf is not installed (npm install --prefix ~/.cache/mapalign/buf @bufbuild/buf)"
  [ -n "${CI:-}" ] && fail "$msg; CI must lint proto/"
  echo "SKIP: $msg"
  exit 77
fi
echo "buf $("$buf" --version 2>&1)"
( cd "$root/proto" && "$buf" lint ) || fail "buf lint reports the violations above (proto/buf.yaml)"

# The configuration is effective: a new violation in mapalign.proto is reported.
rm -rf "$work" && mkdir -p "$work" && cp -r "$root/proto/." "$work/" || fail "cannot copy proto/"
printf '\nmessage lintSelfTest {\n  int32 BadName = 1;\n}\n' >> "$work/mapalign/v1/mapalign.proto"
if ( cd "$work" && "$buf" lint ) > "$work/selftest.log" 2>&1; then
  fail "buf lint accepted a misnamed message and field"
fi
grep -q "lintSelfTest" "$work/selftest.log" || { cat "$work/selftest.log" >&2; fail "unexpected buf output"; }
echo "buf lint: clean; a misnamed message and field are refused"

#!/usr/bin/env bash
# The committed .clang-format over every tracked C++ source and header.
#   bash scripts/format.sh check   lists the files it would change and fails if there are any
#   bash scripts/format.sh fix     rewrites them in place
# The check runs in scripts/test.sh (so in CI) before the build.
set -euo pipefail
cd "$(dirname "$0")/.."
mode=${1:-check}
command -v clang-format > /dev/null || { echo "format.sh: clang-format is not installed" >&2; exit 2; }
mapfile -t files < <(git ls-files '*.cc' '*.h')
case "$mode" in
  fix) clang-format -i "${files[@]}" ;;
  check)
    bad=()
    for f in "${files[@]}"; do
      clang-format --dry-run --Werror "$f" > /dev/null 2>&1 || bad+=("$f")
    done
    if [ "${#bad[@]}" -gt 0 ]; then
      printf 'format.sh: not clang-format clean (bash scripts/format.sh fix):\n' >&2
      printf '  %s\n' "${bad[@]}" >&2
      exit 1
    fi
    echo "format.sh: ${#files[@]} files clang-format clean"
    ;;
  *) echo "usage: format.sh check|fix" >&2; exit 2 ;;
esac

#!/usr/bin/env bash
# Checks that every C++ source of the tree is formatted by .clang-format (clang-format 14, the
# version Debian 12 ships; another major version formats some constructs differently, so the
# check is skipped with exit status 77 there). Usage: scripts/check_format.sh [--fix] [FILE...]
#   --fix   rewrite the files in place instead of checking them
#   FILE    check only these files (default: every .cpp/.hpp under daemon/, client/, proto/, tests/)
# Exit status: 0 formatted, 1 some file is not (each is listed), 77 no clang-format 14.
set -euo pipefail
cd "$(dirname "$0")/.."

fix=0
files=()
for a in "$@"; do
  case "$a" in
    --fix) fix=1 ;;
    -h|--help) sed -n '2,7p' "$0"; exit 0 ;;
    -*) echo "check_format.sh: unknown option $a" >&2; exit 2 ;;
    *) files+=("$a") ;;
  esac
done

cf=""
for c in clang-format-14 clang-format; do
  if command -v "$c" >/dev/null 2>&1 && "$c" --version | grep -q 'version 14\.'; then
    cf=$c
    break
  fi
done
if [ -z "$cf" ]; then
  echo "check_format.sh: clang-format 14 not found (scripts/deps.sh installs it); skipped" >&2
  exit 77
fi

if [ ${#files[@]} -eq 0 ]; then
  mapfile -t files < <(find daemon client proto tests -type f \( -name '*.cpp' -o -name '*.hpp' \) \
    -not -path '*/node_modules/*' | sort)
fi

if [ "$fix" = 1 ]; then
  "$cf" -i "${files[@]}"
  exit 0
fi

# One run over all files; each violation is reported as "FILE:LINE:COL: error: ...".
mapfile -t bad < <("$cf" --dry-run --Werror "${files[@]}" 2>&1 |
  sed -n 's/^\([^:]*\):[0-9]*:[0-9]*: error: code should be clang-formatted.*/\1/p' | sort -u)
if [ ${#bad[@]} -ne 0 ]; then
  echo "check_format.sh: ${#bad[@]} of ${#files[@]} files are not clang-formatted:" >&2
  printf '  %s\n' "${bad[@]}" >&2
  echo "fix them with: scripts/check_format.sh --fix ${bad[*]}" >&2
  exit 1
fi
echo "check_format.sh: ${#files[@]} files formatted"

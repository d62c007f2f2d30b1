#!/usr/bin/env bash
# The service's page as a person uses it: tests/page/test_page.py drives
# headless chromium over WebDriver (Debian's chromium and chromium-driver,
# installed with apt-get when missing; selenium and pytest in a fresh
# venv) against `quadtune serve` listening beyond loopback with a token:
# the token typed once, bad fields refused beside them, a job submitted
# from the form followed to 100 %, its verdict read, its gain file
# downloaded and compared with the API's, its pictures' labels measured, a
# long job cancelled. Leaves the finished job's screenshot at
# target/service.png (docs/service.png is a copy of it).
#
#   scripts/page-check.sh [QUADTUNE_BIN]
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
bin=${1:-$root/target/release/quadtune}
[[ -x $bin ]] || { echo "page-check: no binary $bin (cargo build --release)" >&2; exit 2; }
python=${PYTHON:-python3}
command -v "$python" >/dev/null || { echo "page-check: no $python" >&2; exit 2; }

updated=
need() { # COMMAND PACKAGE
  command -v "$1" >/dev/null 2>&1 && return
  echo "page-check: installing $2" >&2
  [[ -n $updated ]] || { apt-get update -qq >/dev/null; updated=1; }
  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "$2" >/dev/null
}
need chromium chromium
need chromedriver chromium-driver

venv=$(mktemp -d)
trap 'rm -rf "$venv"' EXIT
"$python" -m venv "$venv"
"$venv/bin/pip" install -q --disable-pip-version-check 'selenium>=4.20,<5' pytest
# selenium is given the driver and the browser: nothing is to be fetched.
export SE_OFFLINE=true
QUADTUNE_BIN=$(realpath "$bin") PAGE_SCREENSHOT="$root/target/service.png" \
  "$venv/bin/python" -m pytest -q -p no:cacheprovider "$root/tests/page"

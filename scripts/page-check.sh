#!/usr/bin/env bash
# The service's page in a real headless browser (Debian's chromium,
# installed with apt-get when missing): starts `quadtune serve` on a free
# loopback port with a fresh job store, submits a job, waits for it, loads
# the page, and checks that it shows the finished job, its tuned-vs-paper
# table and its plots; leaves the screenshot at target/page-check.png; then
# serves the same store beyond loopback with a token and checks that the
# page, given the token in its address, shows the job too.
#
#   scripts/page-check.sh [QUADTUNE_BIN]
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
bin=${1:-$root/target/release/quadtune}
[[ -x $bin ]] || { echo "page-check: no binary $bin (cargo build --release)" >&2; exit 2; }

need() { # COMMAND PACKAGE
  command -v "$1" >/dev/null 2>&1 && return
  echo "page-check: installing $2" >&2
  apt-get update -qq >/dev/null
  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "$2" >/dev/null
}
need chromium chromium
need curl curl

work=$(mktemp -d)
server=
cleanup() {
  [[ -n $server ]] && kill "$server" 2>/dev/null || true
  rm -rf "$work"
}
trap cleanup EXIT

# serve LOG ARGS...: starts `quadtune serve ARGS` on the store, its stderr
# in LOG; sets server and port once it listens.
serve() {
  local log=$1
  shift
  "$bin" serve --db "$work/jobs.db" "$@" 2>"$log" &
  server=$!
  for _ in $(seq 100); do
    grep -q "listening on" "$log" 2>/dev/null && break
    sleep 0.1
  done
  port=$(sed -n 's/^quadtune: listening on http:\/\/.*:\([0-9]*\)$/\1/p' "$log" | head -1)
  [[ -n $port ]] || { echo "page-check: the server did not start:" >&2; cat "$log" >&2; exit 1; }
}

serve "$work/serve.log" --addr 127.0.0.1:0
base="http://127.0.0.1:$port"

curl -sf -X POST "$base/v1/jobs" -H 'Content-Type: application/json' \
  -d '{"scenario": "paper", "axis": "roll", "method": "pso+nm", "budget": 200, "seed": 5}' >"$work/job.json"
grep -q '"id":1' "$work/job.json" || { echo "page-check: submit failed: $(cat "$work/job.json")" >&2; exit 1; }
for _ in $(seq 600); do
  curl -sf "$base/v1/jobs/1" | grep -q '"state":"done"' && break
  sleep 0.1
done
curl -sf "$base/v1/jobs/1" | grep -q '"state":"done"' || { echo "page-check: job 1 did not finish" >&2; exit 1; }

browser=(chromium --headless --no-sandbox --disable-gpu --hide-scrollbars
  --window-size=1280,1100 --virtual-time-budget=15000)
"${browser[@]}" --dump-dom "$base/" 2>/dev/null >"$work/dom.html"
for want in 'data-state="done"' 'tuned against the paper gains' '<td>roll</td>' 'plots/roll-step.svg'; do
  grep -q "$want" "$work/dom.html" || { echo "page-check: the page lacks $want" >&2; exit 1; }
done
mkdir -p "$root/target"
"${browser[@]}" --screenshot="$root/target/page-check.png" "$base/" 2>/dev/null
size=$(stat -c %s "$root/target/page-check.png")
((size > 20000)) || { echo "page-check: the screenshot is only $size bytes" >&2; exit 1; }
echo "page-check: the page shows job 1 done with its table and plots; screenshot target/page-check.png ($size bytes)"

# Beyond loopback every request needs the token: the page takes it from
# the address's fragment and sends it with each of its requests.
kill "$server"
wait "$server" 2>/dev/null || true
echo "s3cret-page" >"$work/token"
serve "$work/serve2.log" --addr 0.0.0.0:0 --token-file "$work/token"
tokened="http://127.0.0.1:$port"
code=$(curl -s -o /dev/null -w '%{http_code}' "$tokened/v1/jobs")
[[ $code == 401 ]] || { echo "page-check: a read without the token got $code, not 401" >&2; exit 1; }
"${browser[@]}" --dump-dom "$tokened/#token=s3cret-page" 2>/dev/null >"$work/dom2.html"
for want in 'data-state="done"' 'tuned against the paper gains' '<td>roll</td>'; do
  grep -q "$want" "$work/dom2.html" || { echo "page-check: with the token, the page lacks $want" >&2; exit 1; }
done
echo "page-check: beyond loopback, the page shows job 1 with the token from its address"

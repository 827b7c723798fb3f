#!/usr/bin/env bash
# Regenerates the dashboard's screenshots in docs/images from the browser tests (headless
# Chromium against a real server: needs /usr/bin/chromium and /usr/bin/chromedriver).
#   scripts/dashboard-screenshots.sh
set -euo pipefail
cd "$(dirname "$0")/.."
target="${CARGO_TARGET_DIR:-target}"
cargo test -p strider-server --test it dashboard_browser:: -- --test-threads 1
shots="$target/dashboard-screenshots"
for pair in 03-alarm:dashboard 05b-lost-contact:lost-contact 08-floor-plan:floor-plan 09-crawl:crawl 10-phone:phone; do
  from="${pair%%:*}" to="${pair##*:}"
  test -s "$shots/$from.png" || { echo "missing $shots/$from.png: did the browser test run?" >&2; exit 1; }
  cp "$shots/$from.png" "docs/images/$to.png"
  echo "docs/images/$to.png <- $from.png"
done

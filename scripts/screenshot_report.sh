#!/usr/bin/env bash
# Render a report in headless Chromium and save a screenshot, to look at it as a reader would.
# Needs Debian's chromium (apt-get install chromium). Usage: scripts/screenshot_report.sh runs/quick [out.png]
set -euo pipefail
dir=${1:?usage: $0 RUN_DIR [OUT.png]}
out=${2:-$dir/report-screenshot.png}
profile=$(mktemp -d)
trap 'rm -rf "$profile"' EXIT
chromium --headless --no-sandbox --disable-gpu --disable-quic --no-first-run \
  --disable-background-networking --disable-component-update --disable-sync \
  --user-data-dir="$profile" --window-size=1200,4000 --screenshot="$out" \
  "file://$(cd "$dir" && pwd)/report.html" 2>/dev/null
echo "$out"

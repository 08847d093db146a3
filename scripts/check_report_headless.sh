#!/usr/bin/env bash
# Render OUT_DIR/report.html in headless Chromium and save a screenshot next to it; fails if
# Chromium cannot load it. Usage: scripts/check_report_headless.sh OUT_DIR
# (Debian: apt-get install chromium; the test suite checks the page's structure without it.)
set -euo pipefail
out=${1:?usage: $0 OUT_DIR}
page=$(cd "$out" && pwd)/report.html
test -f "$page" || { echo "no $page"; exit 1; }
profile=$(mktemp -d)
trap 'rm -rf "$profile"' EXIT
chromium --headless --no-sandbox --disable-gpu --disable-quic --no-first-run \
  --disable-background-networking --disable-component-update --disable-sync \
  --user-data-dir="$profile" --window-size=1300,2400 \
  --screenshot="$out/report_screenshot.png" "file://$page" 2>/dev/null
chromium --headless --no-sandbox --disable-gpu --no-first-run --disable-background-networking \
  --user-data-dir="$profile" --dump-dom "file://$page" 2>/dev/null > "$profile/dom.html"
grep -q 'id="defects"' "$profile/dom.html"
test "$(grep -o 'data:image/png;base64' "$profile/dom.html" | wc -l)" -ge 2
echo "rendered $page: screenshot $out/report_screenshot.png, figures and defect table present"

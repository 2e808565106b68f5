#!/usr/bin/env bash
# Copies the web page's front-end libraries from node_modules (installed by `npm ci` from the
# committed package-lock.json) into web/vendor/, with their licences. The page loads only these
# copies: no build step and no network at run time.
set -euo pipefail
cd "$(dirname "$0")/.."
[[ -d node_modules/uplot ]] || npm ci --no-audit --no-fund
out=web/vendor/uplot
mkdir -p "$out"
cp node_modules/uplot/dist/uPlot.esm.js node_modules/uplot/dist/uPlot.min.css node_modules/uplot/LICENSE "$out/"
node -e 'process.stdout.write(require("./node_modules/uplot/package.json").version + "\n")' > "$out/VERSION"
echo "vendor-web: uPlot $(cat "$out/VERSION") -> $out"

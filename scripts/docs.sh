#!/usr/bin/env bash
# Builds the documentation site into docs/_build/html from the installed wheel (built and
# installed into .venv by scripts/install.sh), with Sphinx warnings as errors, then checks every
# internal link of the built pages (scripts/check_links.py).
#
#   bash scripts/docs.sh                 # the whole site, the gallery's examples run (minutes)
#   bash scripts/docs.sh --no-gallery    # the same without running the examples (about a minute)
#   bash scripts/docs.sh --no-install    # reuse the wheel already installed in .venv
#
# Open docs/_build/html/index.html in a browser.
set -euo pipefail
cd "$(dirname "$0")/.."
GALLERY=1
INSTALL=1
for arg in "$@"; do
    case "$arg" in
        --no-gallery) GALLERY=0 ;;
        --no-install) INSTALL=0 ;;
        *) echo "usage: bash scripts/docs.sh [--no-gallery] [--no-install]" >&2; exit 2 ;;
    esac
done
[ "$INSTALL" = 1 ] && bash scripts/install.sh dev,movie
OUT=docs/_build/html
# every build runs every example from scratch on the installed wheel: no pages kept by
# sphinx-gallery from an earlier build (docs/gallery), no caches (docs/_ext/gallery_hooks.py)
rm -rf "$OUT" docs/_build/doctrees docs/_build/gallery-output docs/_build/gallery-cache docs/gallery
echo "== sphinx-build (warnings are errors; gallery: $([ "$GALLERY" = 1 ] && echo run || echo not run)) =="
.venv/bin/python -m sphinx -E -W --keep-going -b html -d docs/_build/doctrees \
    -D plot_gallery="$GALLERY" docs "$OUT"
echo "== internal links =="
.venv/bin/python scripts/check_links.py "$OUT"
echo "site: $OUT/index.html"

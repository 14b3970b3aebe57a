"""Check the internal links of a built HTML site: every relative ``href`` and ``src`` must name a
file of the site, and every ``#fragment`` an ``id`` (or ``name``) in the page it points to.

    python scripts/check_links.py docs/_build/html

External links (``http:``, ``https:``, ``mailto:``, ``//host``) are not fetched (the build
machine may be offline). Prints each broken link with the page it is on, exits 1 if there is
any, else prints how many links it checked.
"""

from __future__ import annotations

import sys
from html.parser import HTMLParser
from pathlib import Path
from urllib.parse import unquote, urlsplit

EXTERNAL = ("http:", "https:", "mailto:", "ftp:", "data:", "javascript:", "//")


class _Page(HTMLParser):
    """The ids and the links of one HTML page."""

    def __init__(self) -> None:
        super().__init__(convert_charrefs=True)
        self.ids: set[str] = set()
        self.links: list[str] = []

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        for key, value in attrs:
            if value is None:
                continue
            if key in ("id", "name"):
                self.ids.add(value)
            elif key == "href" or (key == "src" and tag in ("img", "script", "source", "video")):
                self.links.append(value)


def _parse(path: Path) -> _Page:
    page = _Page()
    page.feed(path.read_text(encoding="utf-8", errors="replace"))
    return page


def broken_links(site: Path) -> tuple[list[str], int]:
    """``(problems, n_checked)`` for the site rooted at ``site``."""
    site = site.resolve()
    # _static/ holds the theme's own files (templates among them), not pages of the site.
    pages = {
        p: _parse(p)
        for p in sorted(site.rglob("*.html"))
        if "_static" not in p.relative_to(site).parts
    }
    problems: list[str] = []
    checked = 0
    for page, parsed in pages.items():
        for link in parsed.links:
            if link.startswith(EXTERNAL) or not link.strip():
                continue
            checked += 1
            parts = urlsplit(link)
            target = (page.parent / unquote(parts.path)).resolve() if parts.path else page
            where = f"{page.relative_to(site)}: {link}"
            if site not in target.parents and target != site:
                problems.append(f"{where} (outside the site)")
                continue
            if target.is_dir():
                target = target / "index.html"
            if not target.exists():
                problems.append(f"{where} (no such file)")
                continue
            frag = unquote(parts.fragment)
            if frag and target.suffix == ".html":
                ids = pages[target].ids if target in pages else _parse(target).ids
                if frag not in ids:
                    problems.append(f"{where} (no anchor #{frag})")
    return problems, checked


def main(argv: list[str]) -> int:
    if len(argv) != 1:
        print(__doc__, file=sys.stderr)
        return 2
    site = Path(argv[0])
    if not (site / "index.html").exists():
        print(f"error: {site} has no index.html (build the site first)", file=sys.stderr)
        return 2
    problems, checked = broken_links(site)
    for p in problems:
        print(f"broken link: {p}")
    if problems:
        print(f"{len(problems)} broken internal links of {checked}")
        return 1
    print(f"internal links: {checked} checked, none broken")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

"""Look at the built documentation site in headless Chromium: the home page, a results page and
the API reference, each as a screenshot, and whether navigation and search work.

    make docs
    python benchmarks/site_check.py site OUT      # needs `pip install playwright` and a Chromium

Serves ``site/`` on localhost (search needs HTTP), then with Playwright driving Chromium
(``--chromium``, default ``/usr/bin/chromium``; Debian's package ``chromium``): opens each page,
counts the images that failed to load, follows the navigation link to the API reference, types
a query into the search box and counts the results. Writes ``OUT/*.png`` and prints a report;
exits 1 if an image is broken, a page is missing, or search finds nothing.
"""

from __future__ import annotations

import argparse
import functools
import http.server
import pathlib
import sys
import threading

PAGES = {
    "home": "",
    "results-repro-3d": "repro-3d/",
    "api": "reference/api/",
}
QUERY = "bandit"


def serve(root: pathlib.Path) -> tuple[http.server.ThreadingHTTPServer, str]:
    class Quiet(http.server.SimpleHTTPRequestHandler):
        def log_message(self, *args) -> None:
            pass

    handler = functools.partial(Quiet, directory=str(root))
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    return server, f"http://127.0.0.1:{server.server_address[1]}/"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("site", type=pathlib.Path)
    ap.add_argument("out", type=pathlib.Path)
    ap.add_argument("--chromium", default="/usr/bin/chromium")
    args = ap.parse_args()
    from playwright.sync_api import sync_playwright

    args.out.mkdir(parents=True, exist_ok=True)
    server, base = serve(args.site)
    ok = True
    flags = ["--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update"]
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=args.chromium, args=flags)
        page = browser.new_page(viewport={"width": 1280, "height": 900})
        for name, path in PAGES.items():
            resp = page.goto(base + path, wait_until="networkidle")
            images = page.eval_on_selector_all(
                "article img", "els => els.map(e => [e.getAttribute('src'), e.complete && e.naturalWidth > 0])"
            )
            broken = [src for src, good in images if not good]
            title = page.title()
            page.screenshot(path=str(args.out / f"{name}.png"), full_page=False)
            print(f"{name}: HTTP {resp.status}, title {title!r}, {len(images)} images, {len(broken)} broken {broken}")
            ok &= resp.status == 200 and not broken
        page.goto(base, wait_until="networkidle")
        page.click("nav >> text=Python API")
        page.wait_for_load_state("networkidle")
        print(f"navigation: home -> 'Python API' link -> {page.url.removeprefix(base)}")
        ok &= page.url.endswith("reference/api/")
        page.keyboard.press("s")  # Material's shortcut: focus the search box
        page.locator("input.md-search__input").press_sequentially(QUERY, delay=50)
        page.wait_for_selector(".md-search-result__item", timeout=30000)
        hits = page.locator(".md-search-result__item").count()
        meta = page.locator(".md-search-result__meta").inner_text()
        page.screenshot(path=str(args.out / "search.png"))
        print(f"search {QUERY!r}: {hits} results shown ({meta.strip()})")
        ok &= hits > 0
        browser.close()
    server.shutdown()
    print("site check:", "passed" if ok else "FAILED")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())

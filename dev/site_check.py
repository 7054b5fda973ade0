"""Look at the built documentation site in headless Chromium: the home page, a results page and
the API reference, each as a screenshot, and whether navigation and search work.

    make docs
    python dev/site_check.py site OUT          # served on localhost
    python dev/site_check.py site OUT --file   # opened from disk, as site/index.html is

Needs `pip install playwright` (the `test` extra) and a Chromium: ``--chromium``, default
``/usr/bin/chromium``, Debian's package ``chromium`` (never `playwright install`, which downloads
a browser). Serves ``site/`` on localhost, or with ``--file`` opens its pages as ``file://`` URLs
with no server, as a reader who opens ``site/index.html`` does (search works there only because
of the offline plugin in ``mkdocs.yml``). Then with Playwright driving Chromium: opens each page,
counts the images that failed to load, follows the navigation link to the API reference, and
makes each search of ``SEARCHES``, typed into the search box, which must list its page among the
results. Writes ``OUT/*.png`` and prints a report; exits 1 if an image is broken, a page is
missing, navigation goes astray, or a search does not find its page (or finds nothing at all).
"""

from __future__ import annotations

import argparse
import functools
import http.server
import pathlib
import sys
import threading

#: pages as the site names them (the offline plugin turns directory URLs off: ``api.html``)
PAGES = {
    "home": "index.html",
    "results-repro-3d": "repro-3d/index.html",
    "api": "reference/api.html",
}
#: query -> the page it must find: a class name only the API reference has (mkdocstrings' page
#: from the docstrings), and argparse's heading only the command-line reference has (the page
#: that docs/hooks/site_hooks.py fills with the commands' --help)
SEARCHES = {
    "AlpEstimator": "reference/api.html",
    "positional": "reference/cli.html",
}
SEARCH_TIMEOUT_MS = 20000


def serve(root: pathlib.Path) -> tuple[http.server.ThreadingHTTPServer, str]:
    class Quiet(http.server.SimpleHTTPRequestHandler):
        def log_message(self, *args) -> None:
            pass

    handler = functools.partial(Quiet, directory=str(root))
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    return server, f"http://127.0.0.1:{server.server_address[1]}/"


def why_search_is_broken(page, site: pathlib.Path) -> str:
    """What a page opened from disk lacks for search (empty where nothing is seen missing)."""
    if not (site / "search" / "search_index.js").is_file():
        return "no search/search_index.js: the site was built without the offline plugin (mkdocs.yml)"
    if page.evaluate("typeof IFrameWorker") == "undefined":
        return "the Web Worker shim (iframe-worker, extra.polyfills in mkdocs.yml) did not load"
    return ""


def search(page, query: str, base: str, expect: str, shot: pathlib.Path) -> bool | None:
    """On the home page, type ``query`` into Material's search box: whether ``expect``'s page is
    among the results; None where there are no results at all (search does not work)."""
    from playwright.sync_api import TimeoutError as PlaywrightTimeout

    page.goto(base + PAGES["home"], wait_until="networkidle")  # a fresh page: no earlier query's results
    page.keyboard.press("s")  # Material's shortcut: open the search and focus the box
    page.locator("input.md-search__input").press_sequentially(query, delay=50)
    try:
        page.wait_for_selector(".md-search-result__item", timeout=SEARCH_TIMEOUT_MS)
    except PlaywrightTimeout:
        meta = page.eval_on_selector(".md-search-result__meta", "e => e.textContent") or ""
        page.screenshot(path=str(shot))
        print(f"search {query!r}: no results after {SEARCH_TIMEOUT_MS / 1000:.0f} s, the box says {meta.strip()!r}")
        return None
    links = page.eval_on_selector_all(".md-search-result__link", "els => els.map(e => e.href)")
    pages = list(dict.fromkeys(link.split("#")[0].removeprefix(base) for link in links))
    meta = page.locator(".md-search-result__meta").inner_text().strip()
    page.screenshot(path=str(shot))
    found = expect in pages
    print(
        f"search {query!r}: {page.locator('.md-search-result__item').count()} results shown ({meta}), "
        f"pages {pages[:5]}: {expect} {'found' if found else 'NOT found'}"
    )
    return found


def goto(page, url: str):
    """Open ``url``: its response (status 200 for a file that is there), or None where it is missing."""
    from playwright.sync_api import Error as PlaywrightError

    for _ in range(2):  # once more where it ran into the error page of an earlier missing file
        try:
            return page.goto(url, wait_until="networkidle")
        except PlaywrightError as e:  # file:// of a missing file: net::ERR_FILE_NOT_FOUND
            error = e.message.splitlines()[0]
            if "interrupted by another navigation" not in error:
                break
    print(f"cannot open {url}: {error}")
    return None


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("site", type=pathlib.Path)
    ap.add_argument("out", type=pathlib.Path)
    ap.add_argument("--chromium", default="/usr/bin/chromium")
    ap.add_argument("--file", action="store_true", help="open the pages from disk (file://), no server")
    args = ap.parse_args()
    from playwright.sync_api import sync_playwright

    if not (args.site / "index.html").is_file():
        print(f"{args.site / 'index.html'} is missing: run `make docs` first")
        return 1
    args.out.mkdir(parents=True, exist_ok=True)
    server = None
    if args.file:
        base = args.site.resolve().as_uri() + "/"
    else:
        server, base = serve(args.site)
    print(f"site at {base}")
    ok = True
    flags = ["--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update"]
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=args.chromium, args=flags)
        page = browser.new_page(viewport={"width": 1280, "height": 900})
        for name, path in PAGES.items():
            resp = goto(page, base + path)
            if resp is None or resp.status != 200:
                print(f"{name}: {path} MISSING" + (f" (HTTP {resp.status})" if resp else ""))
                ok = False
                continue
            images = page.eval_on_selector_all(
                "article img", "els => els.map(e => [e.getAttribute('src'), e.complete && e.naturalWidth > 0])"
            )
            broken = [src for src, good in images if not good]
            page.screenshot(path=str(args.out / f"{name}.png"), full_page=False)
            print(f"{name}: {path}, title {page.title()!r}, {len(images)} images, {len(broken)} broken {broken}")
            ok &= not broken
        goto(page, base + PAGES["home"])
        page.click("nav >> text=Python API")
        page.wait_for_load_state("networkidle")
        went = page.url.removeprefix(base)
        print(f"navigation: home -> 'Python API' link -> {went}" + ("" if went == PAGES["api"] else " (NOT its page)"))
        ok &= went == PAGES["api"]
        for i, (query, expect) in enumerate(SEARCHES.items()):
            found = search(page, query, base, expect, args.out / f"search-{i}.png")
            ok &= bool(found)
            if found is None:  # no results at all: the others would wait as long for nothing
                why = why_search_is_broken(page, args.site) if args.file else ""
                print("search is broken" + (f": {why}" if why else "") + "; the other searches not made")
                break
        browser.close()
    if server is not None:
        server.shutdown()
    print("site check:", "passed" if ok else "FAILED")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())

"""The "What the agent does" page (docs/agent.md) opened from disk in headless Chromium, as the
README tells a reader to open the site: every video on it loads, plays (its frames at two times
differ, and its clock advances) and is not broken; and every file it shows is under 2 MB.

Needs ``make docs`` first (``make test`` builds the site before pytest), Debian's ``chromium`` and
Playwright (the ``test`` extra); skips without them."""

from __future__ import annotations

import importlib.util
import pathlib
import re

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
PAGE_MD = ROOT / "docs" / "agent.md"
VIDEOS = ROOT / "docs" / "agent"
PAGE = ROOT / "site" / "agent.html"
CHROMIUM = pathlib.Path("/usr/bin/chromium")


def page_videos() -> list[str]:
    """The page's video sources, as docs/agent.md writes them."""
    return re.findall(r'<video[^>]*\ssrc="([^"]+)"', PAGE_MD.read_text())


def test_every_video_of_the_page_exists_and_is_under_2_mb():
    sources = page_videos()
    assert len(sources) >= 6, sources  # the 2D demo agent, two 3D agents, a GRIM run's own goals
    for src in sources:
        path = PAGE_MD.parent / src
        assert path.is_file(), f"{PAGE_MD.name} shows {src}, which is missing: make it with docs/agent/make-videos.sh"
    for path in VIDEOS.rglob("*"):
        if path.is_file():
            assert path.stat().st_size < 2_000_000, f"{path} is {path.stat().st_size} bytes: over the page's 2 MB"


@pytest.mark.integration
def test_every_video_loads_and_plays_in_chromium():
    if not CHROMIUM.is_file():
        pytest.skip(f"no {CHROMIUM}: install Debian's chromium (apt-get install chromium) for this check")
    if importlib.util.find_spec("playwright") is None:
        pytest.skip("no Playwright: pip install -e '.[test]' (never `playwright install`: it uses Debian's chromium)")
    if not PAGE.is_file():
        pytest.skip(f"no {PAGE}: run make docs first")
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=str(CHROMIUM), args=["--autoplay-policy=no-user-gesture-required"])
        try:
            page = browser.new_page(viewport={"width": 1400, "height": 1000})
            page.goto(PAGE.as_uri())
            n = page.locator("video").count()
            assert n == len(page_videos()), f"the built page has {n} videos, docs/agent.md {len(page_videos())}"
            for i in range(n):
                video = page.locator("video").nth(i)
                video.scroll_into_view_if_needed()
                # every wait ends within 10 s: a broken file may never fire its events
                meta = video.evaluate(
                    """async v => {
                        v.pause();
                        v.controls = false;  // the pictures compared below are the video's, not its time bar's
                        let why = null;
                        if (v.readyState < 2) why = await new Promise(done => {
                            v.addEventListener('loadeddata', () => done(null), {once: true});
                            v.addEventListener('error', () => done('error ' + (v.error && v.error.code)), {once: true});
                            setTimeout(() => done('no frame after 10 s'), 10000);
                            v.load();
                        });
                        return {src: v.currentSrc, why, w: v.videoWidth, h: v.videoHeight, d: v.duration};
                    }"""
                )
                assert meta["why"] is None, f"{meta['src']} does not load: {meta['why']}"
                assert meta["w"] > 100 and meta["h"] > 100 and meta["d"] > 1.0, meta
                shots = []
                for t in (0.1 * meta["d"], 0.7 * meta["d"]):
                    video.evaluate(
                        "async (v, t) => { v.currentTime = t; await new Promise(r => { v.addEventListener('seeked', r, "
                        "{once: true}); setTimeout(r, 10000); }); }",
                        t,
                    )
                    shots.append(video.screenshot())
                same = shots[0] == shots[1]
                assert not same, f"{meta['src']}: the same picture at two times"
                advanced = video.evaluate(
                    """async v => { v.muted = true; v.currentTime = 0;
                        await Promise.race([v.play(), new Promise(r => setTimeout(r, 10000))]);
                        await new Promise(r => setTimeout(r, 600)); v.pause(); return v.currentTime; }"""
                )
                assert advanced > 0.2, f"{meta['src']}: played 0.6 s but its clock reads {advanced}"
        finally:
            browser.close()

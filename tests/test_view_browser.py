"""The view page in a real browser, opened as a user opens it: Debian's Chromium, headless, on
the file:// URL of the page (no server), driven through Debian's ChromeDriver by Selenium.

For a DH arm (paper-sim1) and a robot with meshes (the Panda): the page loads with no console
error; the WebGL canvas is not blank; the player's slider poses the arm at two times, and the two
screenshots differ where the arm (and its ghost) moved, while the same time twice gives the
same picture; the space bar pauses the clock, and (on the DH page) the play/pause button runs
and stops it. .ci/run installs Chromium; without it the
test is skipped, saying how to install it. FLEXJOINT_SCREENSHOTS=folder keeps the screenshots.
"""

from __future__ import annotations

import io
import os
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
CHROMEDRIVER = shutil.which("chromedriver")
pytestmark = pytest.mark.skipif(
    not (CHROMIUM and CHROMEDRIVER),
    reason="no Chromium and ChromeDriver here: apt-get install -y chromium chromium-driver (.ci/run does)")
pytest.importorskip("viser", reason="the view extra (viser) is not installed: pip install 'flexjoint[view]'")
webdriver = pytest.importorskip("selenium.webdriver", reason="selenium is in the test extra")

from view_helpers import smooth_move, write_run_folder  # noqa: E402

from flexjoint.scenario.run_folder import view_run  # noqa: E402

#: The flags of a headless, sandbox-less, offline Chromium with software WebGL.
FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--enable-unsafe-swiftshader", "--window-size=720,540", "--hide-scrollbars")
#: Longest wait for the page's first picture and for a picture to settle (a software renderer on
#: a loaded machine).
PATIENCE = 120.0
PANDA_READY = np.array([0.0, -0.785398, 0.0, -2.356194, 0.0, 1.570796, 0.785398])
MOVES = {  # scenario -> (q0, q1) of a 2 s move; the arm lags its reference by 0.4 s
    "paper-sim1": (np.zeros(3), np.array([1.2, 0.6, -0.9])),
    "panda-elastic": (PANDA_READY, PANDA_READY + np.array([1.2, 0.5, -0.6, 0.8, 0.5, -0.6, 1.0])),
}


@pytest.fixture(scope="module")
def browser():
    from selenium.webdriver.chrome.service import Service

    options = webdriver.ChromeOptions()
    options.binary_location = CHROMIUM
    for flag in FLAGS:
        options.add_argument(flag)
    profile = tempfile.mkdtemp(prefix="flexjoint-chromium-")
    options.add_argument(f"--user-data-dir={profile}")
    options.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    driver = webdriver.Chrome(options=options, service=Service(CHROMEDRIVER))
    driver.set_page_load_timeout(PATIENCE)
    yield driver
    driver.quit()
    shutil.rmtree(profile, ignore_errors=True)


def _page(tmp_path_factory, scenario: str) -> Path:
    t = np.linspace(0.0, 2.0, 201)
    q0, q1 = MOVES[scenario]
    run = write_run_folder(tmp_path_factory.mktemp(scenario), scenario, t, smooth_move(q0, q1, t, lag=0.4),
                           smooth_move(q0, q1, t))
    return view_run(run, fps=30)[0]


def _canvas(driver) -> tuple[int, int, int, int]:
    box = driver.execute_script("""
        const c = [...document.querySelectorAll('canvas')].filter(c => c.width > 0 && c.height > 0)
            .sort((a, b) => b.width * b.height - a.width * a.height)[0];
        if (!c) return null;
        const r = c.getBoundingClientRect();
        return [r.left, r.top, r.right, r.bottom];""")
    return None if box is None else tuple(int(round(v)) for v in box)


def _shot(driver, box) -> np.ndarray:
    from PIL import Image

    image = np.asarray(Image.open(io.BytesIO(driver.get_screenshot_as_png())).convert("RGB")).astype(int)
    left, top, right, bottom = box
    return image[top:bottom, left:right]


def _settled(driver, box) -> np.ndarray:
    """A screenshot of the canvas once it has stayed the same picture for a second (a busy
    renderer may show one stale frame twice)."""
    before, since, start = _shot(driver, box), time.monotonic(), time.monotonic()
    while time.monotonic() - start < PATIENCE:
        time.sleep(0.25)
        now = _shot(driver, box)
        if not np.array_equal(now, before):
            before, since = now, time.monotonic()
        elif time.monotonic() - since >= 1.0:
            return now
    raise AssertionError(f"the picture did not settle in {PATIENCE:.0f} s")


def _paused(driver) -> bool:
    """Whether the player's button offers to play (tabler's player-play icon)."""
    return bool(driver.execute_script(
        "return !!document.querySelector('.mantine-Paper-root .mantine-ActionIcon-root svg[class*=player-play]')"))


def _seek(driver, fraction: float) -> float:
    """Click the player's slider at ``fraction`` of its length (which pauses the player there);
    the time the player then shows, s."""
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.by import By

    slider = driver.find_element(By.CSS_SELECTOR, ".mantine-Slider-root")
    clock = driver.find_element(By.CSS_SELECTOR, ".mantine-NumberInput-input")
    start = time.monotonic()
    while time.monotonic() - start < PATIENCE:
        offset = int((fraction - 0.5) * slider.size["width"])
        ActionChains(driver).move_to_element_with_offset(slider, offset, 0).click().perform()
        wait = time.monotonic()
        while time.monotonic() - wait < 10.0:  # a busy page takes its time to handle the click
            if _paused(driver):
                shown = clock.get_attribute("value")
                time.sleep(0.2)
                if clock.get_attribute("value") == shown:
                    return float(shown)
            time.sleep(0.1)
    raise AssertionError(f"the player did not pause in {PATIENCE:.0f} s")


def _arm_like(image: np.ndarray) -> np.ndarray:
    """Pixels of the arm or its ghost: a hue (the links' blue, the joints' orange, the ghost's
    green) or dark (the Panda's black parts, joint axes), not the white background, the light
    grey grid or a shadow."""
    return (image.max(axis=-1) - image.min(axis=-1) > 40) | (image.max(axis=-1) < 110)


@pytest.mark.slow
@pytest.mark.parametrize("scenario", sorted(MOVES))
def test_the_page_in_chromium(browser, tmp_path_factory, scenario):
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.by import By
    from selenium.webdriver.common.keys import Keys
    from selenium.webdriver.support.ui import WebDriverWait

    page = _page(tmp_path_factory, scenario)
    browser.get_log("browser")  # what an earlier page logged is not this page's
    start = time.monotonic()
    browser.get(page.resolve().as_uri())
    WebDriverWait(browser, PATIENCE).until(
        lambda d: _canvas(d) is not None and d.find_elements(By.CSS_SELECTOR, ".mantine-Slider-root"))
    # the space bar pauses the player: a software renderer then draws a still scene, and answers
    ActionChains(browser).send_keys(Keys.SPACE).perform()
    WebDriverWait(browser, PATIENCE).until(_paused)
    clock = browser.find_element(By.CSS_SELECTOR, ".mantine-NumberInput-input")
    stopped = clock.get_attribute("value")
    time.sleep(1.0)
    assert clock.get_attribute("value") == stopped, "pause did not stop the clock"
    for close in browser.find_elements(By.CSS_SELECTOR, ".mantine-Notification-closeButton"):
        close.click()  # "Software WebGL rendering detected": true here, and over the picture
    box = _canvas(browser)
    assert box[2] - box[0] > 400 and box[3] - box[1] > 250, box
    early = _seek(browser, 0.15)
    first = _settled(browser, box)
    loaded = time.monotonic() - start
    late = _seek(browser, 0.8)
    second = _settled(browser, box)
    assert _seek(browser, 0.15) == early
    again = _settled(browser, box)

    colours = len(np.unique(first.reshape(-1, 3), axis=0))
    assert colours > 200, f"a blank canvas: {colours} colours"
    assert _arm_like(first).mean() > 0.003, "no arm in the picture"
    assert 0.2 < early < 0.5 and 1.4 < late < 1.8, (early, late)
    if not np.array_equal(first, again) and os.environ.get("FLEXJOINT_SCREENSHOTS"):
        from PIL import Image

        Image.fromarray(again.astype(np.uint8)).save(Path(os.environ["FLEXJOINT_SCREENSHOTS"]) / "again.png")
        Image.fromarray(first.astype(np.uint8)).save(Path(os.environ["FLEXJOINT_SCREENSHOTS"]) / "first.png")
    moved = np.abs(first - second).max(axis=-1) > 24
    assert 0.002 < moved.mean() < 0.3, f"{moved.mean():.2%} of the canvas changed"
    # the same time twice: nearly the same picture (the clock shows the time rounded, so two clicks
    # at one place need not land on the same instant: on the Panda under load the pictures
    # differed by 7 % of what the move between the two times changes)
    redrawn = np.abs(first - again).max(axis=-1) > 24
    assert redrawn.mean() < 0.25 * moved.mean(), f"the same time twice: {redrawn.mean():.3%} of the canvas differs"
    arm_there = _arm_like(first) | _arm_like(second)
    assert (moved & arm_there).sum() > 0.25 * moved.sum(), "the picture changed away from the arm"

    if scenario == "paper-sim1":  # one page is enough for the player's button (a software renderer
        # takes a minute to answer the Panda's page while it plays)
        play = browser.find_element(By.CSS_SELECTOR, ".mantine-Paper-root .mantine-ActionIcon-root")
        play.click()  # the clock runs, then stops
        WebDriverWait(browser, PATIENCE).until(lambda d: not _paused(d) and float(clock.get_attribute("value")) != early)
        play.click()
        WebDriverWait(browser, PATIENCE).until(_paused)

    errors = [e for e in browser.get_log("browser") if e["level"] == "SEVERE"]
    assert not errors, errors
    keep = os.environ.get("FLEXJOINT_SCREENSHOTS")
    if keep:
        from PIL import Image

        Path(keep).mkdir(parents=True, exist_ok=True)
        for name, image in (("early", first), ("late", second)):
            Image.fromarray(image.astype(np.uint8)).save(Path(keep) / f"{scenario}-{name}.png")
    print(f"{scenario}: first settled picture {loaded:.1f} s after opening, {page.stat().st_size / 1e6:.2f} MB")

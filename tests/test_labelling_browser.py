"""End to end in real headless Chromium: a person labels a batch by clicking and by keys.

Needs Debian's ``chromium`` and ``chromium-driver`` (``.ci/run`` installs them); skipped,
saying so, where they are missing. ``EPS_SCREENSHOT=path.png`` saves the labelling page.
"""

from __future__ import annotations

import math
import os
import shutil
import time
from pathlib import Path

import pytest
import torch

from eps_torchrl.envs import load_layout, make_navigation
from eps_torchrl.labelling import LabellingServer, LabelStore, domain_png, navigation_clips

CHROMIUM, DRIVER = shutil.which("chromium"), shutil.which("chromedriver")
pytestmark = pytest.mark.skipif(not (CHROMIUM and DRIVER),
                                reason="needs Debian's chromium and chromium-driver (apt-get install "
                                       "chromium chromium-driver)")


@pytest.fixture
def browser(tmp_path: Path):
    webdriver = pytest.importorskip("selenium.webdriver")
    from selenium.webdriver.chrome.service import Service

    options = webdriver.ChromeOptions()
    options.binary_location = CHROMIUM
    for flag in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync",
                 "--window-size=1000,800", f"--user-data-dir={tmp_path / 'chrome'}"):
        options.add_argument(flag)
    driver = webdriver.Chrome(service=Service(executable_path=DRIVER), options=options)
    yield driver
    driver.quit()


def test_a_person_labels_a_batch_in_chromium(tmp_path: Path, browser) -> None:
    from selenium.webdriver.common.by import By
    from selenium.webdriver.common.keys import Keys
    from selenium.webdriver.support.ui import WebDriverWait

    env = make_navigation("d1", batch_size=8, seed=0)
    torch.manual_seed(0)
    pairs = env.rollout(10, break_when_any_done=False).reshape(4, 2, 10)
    store = LabelStore(tmp_path / "labels.sqlite")
    store.add_pairs(pairs, navigation_clips(pairs, 7))
    server = LabellingServer(store, domain_png(load_layout("d1")), port=0).start()
    wait = WebDriverWait(browser, 15)
    try:
        browser.get(server.url)
        assert "what you expected" in browser.find_element(By.TAG_NAME, "h1").text
        browser.find_element(By.ID, "who").send_keys("tester")
        browser.find_element(By.ID, "begin").click()

        def showing(pair_id: int) -> None:
            wait.until(lambda d: d.find_element(By.TAG_NAME, "body").get_attribute("data-pair-id")
                       == str(pair_id) and d.find_element(By.ID, "btn-left").is_enabled())

        showing(1)
        assert "You have answered 0 · 4 of 4" in browser.find_element(By.ID, "progress").text
        if os.environ.get("EPS_SCREENSHOT"):
            time.sleep(1.2)  # let the clips animate part of the way
            browser.save_screenshot(os.environ["EPS_SCREENSHOT"])
        browser.find_element(By.ID, "btn-left").click()
        showing(2)
        browser.find_element(By.ID, "btn-right").click()
        showing(3)
        browser.find_element(By.TAG_NAME, "body").send_keys(Keys.ARROW_DOWN)  # equally good
        showing(4)
        browser.find_element(By.TAG_NAME, "body").send_keys(Keys.ARROW_UP)  # can't tell
        wait.until(lambda d: d.find_element(By.ID, "done").is_displayed())
        assert "You have answered 4 · 0 of 4" in browser.find_element(By.ID, "progress").text
        # The path was drawn: the canvas is not blank.
        drawn = browser.execute_script(
            "const c = document.getElementById('left'); const d = c.getContext('2d')"
            ".getImageData(0, 0, c.width, c.height).data; let n = 0;"
            "for (let i = 0; i < d.length; i += 4) if (d[i] > 200 && d[i+1] < 80) n++; return n;")
        assert drawn > 0
    finally:
        server.stop()
    data = store.to_dataset()
    assert data.annotators == ["tester"] and len(data) == 4
    assert data.labels[:3].tolist() == [1.0, 0.0, 0.5] and math.isnan(data.labels[3])
    assert data.skipped.tolist() == [False, False, False, True]
    assert torch.equal(data.pairs["observation"], pairs["observation"].float())

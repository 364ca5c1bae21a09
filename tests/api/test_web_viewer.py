"""The web viewer at ``/`` driven in headless Chromium against a real coordinator.

A real redis-server, a real ``lightnet serve lightop`` worker and a real ``lightnet serve
coordinator`` (uvicorn) on free ports, with an API token set. The page is used as a person would:
type the token, pick the example scene and a network, click Render; then the image the page shows
(its canvas pixels) must equal the API's ``image.png``, for the beauty image, a node layer and an
exposure. Chromium and chromedriver come from Debian (``scripts/ci-browser.sh``, run by scripts/test.sh); a missing
browser fails these tests instead of skipping them.
"""

from __future__ import annotations

import base64
import copy
import io
import os
import re
import shutil
import tempfile
from pathlib import Path

import httpx
import numpy as np
import pytest
import yaml
from PIL import Image

from helpers.coordinator import Coordinator
from helpers.scene_docs import scene_doc

TOKEN = "viewer-test-token"
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
CHROMEDRIVER = shutil.which("chromedriver")
RENDER_TIMEOUT = 300  # first renders compile kernels on a 2-core machine
CHROME_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                "--disable-background-networking", "--disable-component-update", "--disable-sync",
                "--disable-dev-shm-usage", "--window-size=1500,950"]


def _missing(what: str) -> None:
    # scripts/test.sh installs the browser: its absence is a broken setup, not a skip
    pytest.fail(f"{what} (scripts/test.sh installs chromium, chromium-driver and selenium)")


try:
    from selenium import webdriver
    from selenium.common.exceptions import TimeoutException
    from selenium.webdriver.chrome.service import Service
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support.ui import Select, WebDriverWait
except ImportError:  # pragma: no cover - depends on the machine
    webdriver = None


@pytest.fixture(scope="module")
def server(redis_server, lightop, tmp_path_factory):
    """A real coordinator (uvicorn) with an API token, beside a real lightop worker."""
    with Coordinator(redis_server.url, tmp_path_factory.mktemp("viewer"), env={"LIGHTNET_API_TOKEN": TOKEN}) as coord:
        yield coord


@pytest.fixture(scope="module")
def browser():
    if webdriver is None:
        _missing("selenium is not installed")
    if not CHROMIUM or not CHROMEDRIVER:
        _missing("chromium or chromedriver not found")
    opts = webdriver.ChromeOptions()
    opts.binary_location = CHROMIUM
    for flag in CHROME_FLAGS:
        opts.add_argument(flag)
    profile = tempfile.mkdtemp(prefix="lightnet-chromium-")
    opts.add_argument(f"--user-data-dir={profile}")
    opts.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    driver = webdriver.Chrome(service=Service(executable_path=CHROMEDRIVER), options=opts)
    driver.set_page_load_timeout(60)
    try:
        yield driver
    finally:
        try:
            for entry in driver.get_log("browser"):
                if entry["level"] == "SEVERE":
                    print("browser console:", entry["message"])
        finally:
            driver.quit()
            shutil.rmtree(profile, ignore_errors=True)


def api(server, path: str) -> httpx.Response:
    r = httpx.get(server.url + path, headers={"Authorization": f"Bearer {TOKEN}"}, timeout=30)
    r.raise_for_status()
    return r


def png_pixels(data: bytes) -> np.ndarray:
    return np.asarray(Image.open(io.BytesIO(data)).convert("RGB"))


def canvas_pixels(driver) -> np.ndarray:
    url = driver.execute_script("return document.getElementById('image').toDataURL('image/png');")
    assert url.startswith("data:image/png;base64,")
    return png_pixels(base64.b64decode(url.split(",", 1)[1]))


def wait(driver, cond, timeout: float, what: str):
    try:
        return WebDriverWait(driver, timeout, poll_frequency=0.1).until(lambda d: cond(d))
    except TimeoutException:
        state = driver.execute_script(
            "const c = document.getElementById('image');"
            "return [document.getElementById('job-state').dataset.state, JSON.stringify(c.dataset),"
            " document.getElementById('job-reason').textContent, document.getElementById('form-error').textContent];")
        pytest.fail(f"timed out waiting for {what}; page: {state}")


def shown(driver, job: str, layer: str = "", exposure: str = "0"):
    """The canvas holds the finished image of ``job`` for that layer and exposure."""
    ds = driver.execute_script("return Object.assign({}, document.getElementById('image').dataset);")
    return (ds.get("job") == job and ds.get("final") == "true" and ds.get("layer", "") == layer
            and ds.get("exposure") == exposure)


def graph_nodes(driver) -> set[str]:
    # One script call: the graph is redrawn every second, so element handles go stale.
    return set(driver.execute_script(
        "return [...document.querySelectorAll('#graph g.node')].map((g) => g.dataset.node);"))


def screenshot(driver, name: str) -> None:
    folder = os.environ.get("LIGHTNET_VIEWER_SHOTS")
    if folder:
        driver.save_screenshot(str(Path(folder) / f"viewer-{name}.png"))


def open_page(browser, server) -> None:
    """The page, fresh, with the token it kept in localStorage (typed in when there is none)."""
    browser.get(server.url + "/")
    token = browser.find_element(By.ID, "token")
    if token.get_attribute("value") != TOKEN:
        token.clear()
        token.send_keys(TOKEN)
        browser.execute_script("arguments[0].dispatchEvent(new Event('change'));", token)
    wait(browser, lambda d: d.find_elements(By.CSS_SELECTOR, "#network option")
         and d.find_elements(By.CSS_SELECTOR, "#scene-example option"), 30, "the choices to load")


def fill_job_form(browser, server, network: str, placement: str, fields: dict[str, str]) -> None:
    """The Cornell box example, ``network`` and ``placement`` chosen, ``fields`` typed into the form."""
    cornell = next(e for e in api(server, "/v1/examples").json()["examples"] if e["name"] == "cornell-box")
    Select(browser.find_element(By.ID, "scene-example")).select_by_value(cornell["scene"])
    Select(browser.find_element(By.ID, "network")).select_by_value(network)
    Select(browser.find_element(By.ID, "placement")).select_by_value(placement)
    for field, value in fields.items():
        el = browser.find_element(By.ID, field)
        el.clear()
        el.send_keys(value)


def test_token_gates_the_page_then_it_offers_the_apis_examples_and_networks(browser, server):
    browser.get(server.url + "/")
    browser.execute_script("localStorage.clear();")
    browser.get(server.url + "/")
    wait(browser, lambda d: "unauthorized" in d.find_element(By.ID, "form-error").text, 30,
         "the page to report the missing token")
    token = browser.find_element(By.ID, "token")
    token.send_keys(TOKEN)
    browser.execute_script("arguments[0].dispatchEvent(new Event('change'));", token)
    wait(browser, lambda d: d.find_elements(By.CSS_SELECTOR, "#network option")
         and d.find_elements(By.CSS_SELECTOR, "#scene-example option"), 30, "the choices to load")
    assert browser.find_element(By.ID, "form-error").text == ""
    examples = api(server, "/v1/examples").json()["examples"]
    networks = api(server, "/v1/networks").json()["networks"]
    shown_examples = [o.get_attribute("value") for o in browser.find_elements(By.CSS_SELECTOR, "#scene-example option")]
    shown_networks = [o.get_attribute("value") for o in browser.find_elements(By.CSS_SELECTOR, "#network option")]
    assert shown_examples == [e["scene"] for e in examples]
    assert shown_networks == [n["name"] for n in networks]
    assert "cornell-box" in [e["name"] for e in examples]
    # Before any job, the graph shows the chosen preset.
    Select(browser.find_element(By.ID, "network")).select_by_value("caustics")
    preset = next(n for n in networks if n["name"] == "caustics")
    want = {n["name"] for n in preset["nodes"]}
    wait(browser, lambda d: graph_nodes(d) == want, 10, f"the graph of {sorted(want)}")


def test_submit_from_the_page_watch_it_render_and_see_the_apis_image(browser, server):
    open_page(browser, server)
    fill_job_form(browser, server, "caustics", "cluster", {"spp": "2", "width": "48", "height": "40", "seed": "7"})
    browser.find_element(By.ID, "submit").click()

    wait(browser, lambda d: d.find_element(By.ID, "job-title").text.startswith("j"), 30, "the job to be submitted")
    job_id = browser.find_element(By.ID, "job-title").text
    wait(browser, lambda d: d.find_element(By.ID, "job-state").get_attribute("data-state") in ("rendering", "done"),
         RENDER_TIMEOUT, "the job to render")
    screenshot(browser, "rendering")
    wait(browser, lambda d: shown(d, job_id), RENDER_TIMEOUT, "the finished image")
    screenshot(browser, "done")

    job = api(server, f"/v1/jobs/{job_id}").json()
    assert job["state"] == "done"
    assert (job["width"], job["height"], job["spp"], job["seed"]) == (48, 40, 2, 7)
    assert job["network"] == "caustics"
    total = job["tiles"]["total"]
    assert browser.find_element(By.ID, "progress-text").text == f"{total} / {total} tiles"
    # Every tile came through the page's event stream exactly once.
    assert browser.find_element(By.ID, "image").get_attribute("data-tiles-seen") == str(total)

    beauty = canvas_pixels(browser)
    assert beauty.shape == (40, 48, 3)
    api_png = png_pixels(api(server, f"/v1/jobs/{job_id}/image.png?exposure=0").content)
    np.testing.assert_array_equal(beauty, api_png)
    assert beauty.max() > 0, "the page shows a black image"

    # The job is in the list, the graph shows its nodes, the table its phases.
    rows = [tr.get_attribute("data-job") for tr in browser.find_elements(By.CSS_SELECTOR, "#jobs tbody tr")]
    assert job_id in rows
    assert graph_nodes(browser) == {n["name"] for n in job["nodes"]}
    phases = {tr.find_elements(By.TAG_NAME, "td")[0].text: tr.find_elements(By.TAG_NAME, "td")[1].text
              for tr in browser.find_elements(By.CSS_SELECTOR, "#phases tbody tr")}
    for name, seconds in job["phases"].items():
        assert phases[name] == f"{seconds:.3f}"
    assert "render frame" in phases
    # The cost table: a row per cluster node the API has a measured cost for, with its numbers.
    costed = {n["name"]: n["cost"] for n in job["nodes"] if n["cost"]}
    assert costed and all(c["source"] == "measured" for c in costed.values())
    rows_of = lambda d: {tr.get_attribute("data-node"): [td.text for td in tr.find_elements(By.TAG_NAME, "td")]  # noqa: E731
                         for tr in d.find_elements(By.CSS_SELECTOR, "#cost tbody tr")}
    wait(browser, lambda d: set(rows_of(d)) == set(costed), 10, "the cost table")
    for name, cells in rows_of(browser).items():
        assert cells[1] == f"{costed[name]['cpu_s_per_request'] * 1e6:.2f}" and cells[2] == f"{costed[name]['setup_s']:.3f}"

    # A node layer: the page's layer button shows exactly the API's layer image.
    assert set(job["layers"]) >= {"direct", "caustic", "total"}
    buttons = {b.get_attribute("data-layer"): b for b in browser.find_elements(By.CSS_SELECTOR, "#layers button")}
    assert set(buttons) == {"", *job["layers"]}
    buttons["direct"].click()
    wait(browser, lambda d: shown(d, job_id, layer="direct"), 30, "the direct layer")
    direct = canvas_pixels(browser)
    np.testing.assert_array_equal(direct, png_pixels(api(server, f"/v1/jobs/{job_id}/image.png?layer=direct&exposure=0").content))
    assert not np.array_equal(direct, beauty), "the direct layer looks like the beauty image (emitters missing?)"

    # Exposure: one stop brighter, same as the API's.
    browser.execute_script("const e = document.getElementById('exposure'); e.value = '1';"
                           "e.dispatchEvent(new Event('change'));")
    wait(browser, lambda d: shown(d, job_id, layer="direct", exposure="1"), 30, "the brighter layer")
    np.testing.assert_array_equal(
        canvas_pixels(browser), png_pixels(api(server, f"/v1/jobs/{job_id}/image.png?layer=direct&exposure=1").content))


def test_upload_a_scene_folder_with_a_mesh_and_see_validation_problems(browser, server, tmp_path):
    open_page(browser, server)
    doc = scene_doc(width=32, height=24)
    doc["shapes"].append({"type": "mesh", "file": "meshes/tri.obj", "material": "white"})
    folder = tmp_path / "upload"
    (folder / "meshes").mkdir(parents=True)
    (folder / "meshes" / "tri.obj").write_text("v -0.3 -1 -0.3\nv 0.3 -1 -0.3\nv 0 -0.4 0\nf 1 2 3\n")
    (folder / "scene.yaml").write_text(yaml.safe_dump(doc))
    bad = copy.deepcopy(doc)
    bad["camera"]["width"] = -3
    del bad["shapes"][-1]
    (tmp_path / "bad.yaml").write_text(yaml.safe_dump(bad))
    Select(browser.find_element(By.ID, "network")).select_by_value("direct")
    Select(browser.find_element(By.ID, "placement")).select_by_value("manifest")
    for field in ("width", "height"):
        browser.find_element(By.ID, field).clear()

    # A scene that does not validate: the page lists the problem with its path, no job starts.
    before = browser.find_element(By.ID, "job-title").text
    browser.find_element(By.ID, "scene-file").send_keys(str(tmp_path / "bad.yaml"))
    browser.find_element(By.ID, "submit").click()
    wait(browser, lambda d: "camera.width" in d.find_element(By.ID, "form-error").text, 30, "the validation problem")
    assert browser.find_element(By.ID, "job-title").text == before

    # A folder: the scene and its mesh under the path the scene names.
    browser.find_element(By.ID, "scene-folder").send_keys(str(folder))
    assert browser.find_element(By.CSS_SELECTOR, "input[name=scene-src][value=folder]").is_selected()
    browser.find_element(By.ID, "submit").click()
    wait(browser, lambda d: d.find_element(By.ID, "job-title").text not in (before, ""), 30, "the upload's job")
    job_id = browser.find_element(By.ID, "job-title").text
    wait(browser, lambda d: shown(d, job_id), RENDER_TIMEOUT, "the uploaded scene's image")
    job = api(server, f"/v1/jobs/{job_id}").json()
    scene = api(server, f"/v1/scenes/{job['scene']}").json()
    assert scene["meshes"] == 1 and {f["name"] for f in scene["files"]} == {"scene.yaml", "meshes/tri.obj"}
    assert (job["width"], job["height"], job["network"]) == (32, 24, "direct")
    np.testing.assert_array_equal(canvas_pixels(browser),
                                  png_pixels(api(server, f"/v1/jobs/{job_id}/image.png?exposure=0").content))


def test_cancel_from_the_page(browser, server):
    open_page(browser, server)
    # Minutes of work on any machine, so the click lands while it renders.
    fill_job_form(browser, server, "pathtrace", "cluster", {"spp": "2048", "width": "128", "height": "128"})
    before = browser.find_element(By.ID, "job-title").text
    browser.find_element(By.ID, "submit").click()
    wait(browser, lambda d: d.find_element(By.ID, "job-title").text not in (before, ""), 30, "the job")
    job_id = browser.find_element(By.ID, "job-title").text
    wait(browser, lambda d: d.find_element(By.ID, "cancel").is_displayed(), 30, "the cancel button")
    # While it renders, the graph shows the node's live queue and rate from GET /v1/cluster.
    nodes = {n["name"] for n in api(server, f"/v1/jobs/{job_id}").json()["nodes"]}
    live = "return [...document.querySelectorAll('#graph text.stats.live')].map((t) => [t.dataset.stat, t.textContent]);"
    busy = re.compile(r"^(?!0 )[0-9.]+[kM]? req/s$")  # a rate above zero: the node is computing
    got = wait(browser, lambda d: [x for x in d.execute_script(live) if x[0] in nodes and busy.match(x[1])],
               RENDER_TIMEOUT, "a live request rate in the graph")
    assert all(name in nodes for name, _ in got)
    screenshot(browser, "live-graph")
    browser.find_element(By.ID, "cancel").click()
    wait(browser, lambda d: d.find_element(By.ID, "job-state").get_attribute("data-state") == "cancelled", 60,
         "the page to show the cancellation")
    assert api(server, f"/v1/jobs/{job_id}").json()["state"] == "cancelled"
    assert not browser.find_element(By.ID, "cancel").is_displayed()


def test_setup_progress_shows_under_the_canvas(browser, server):
    # Issue 24, item 2: a job's lighting setup (the gi network's photons and irradiance cache on
    # the cluster) shows its progress under the canvas until the first tile, then the line clears.
    open_page(browser, server)
    browser.execute_script("window.setupSeen = []; const el = document.getElementById('job-setup');"
                           "new MutationObserver(() => window.setupSeen.push(el.textContent))"
                           ".observe(el, {childList: true, characterData: true, subtree: true});")
    fill_job_form(browser, server, "gi", "cluster", {"spp": "1", "width": "32", "height": "24"})
    before = browser.find_element(By.ID, "job-title").text
    browser.find_element(By.ID, "submit").click()
    wait(browser, lambda d: d.find_element(By.ID, "job-title").text not in (before, ""), 30, "the job")
    job_id = browser.find_element(By.ID, "job-title").text
    wait(browser, lambda d: shown(d, job_id), RENDER_TIMEOUT, "the gi job's image")
    lines = [s for s in browser.execute_script("return window.setupSeen;") if s]
    line = re.compile(r"^setup: .+, tasks [0-9,]+/[0-9,]+ \(node \w+\)$")
    assert lines and all(line.match(s) for s in lines), lines
    assert any("irradiance cache round 1" in s for s in lines), lines
    assert browser.find_element(By.ID, "job-setup").text == ""   # cleared by the tiles

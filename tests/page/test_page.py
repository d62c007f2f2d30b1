"""The service's page as a person uses it, in headless chromium driven over
WebDriver (Debian's chromium-driver, through selenium).

One server for the module, listening beyond loopback with a token, so that
every request the page makes must carry it; one browser. The tests run in
file order, each going on from the page the last left: the token typed
once; bad fields refused beside their fields; a job submitted from the
form, its bar at 100 % with why it stopped, its verdict checked against the
API's gain file, that file downloaded and compared byte for byte, the
pictures' labels measured on screen; a long job cancelled from its row.
QUADTUNE_BIN names the binary; PAGE_SCREENSHOT, where the finished job's
screenshot goes (default target/service.png).
"""

import json
import os
import pathlib
import re
import shutil
import subprocess
import time
import urllib.request

import pytest
from selenium import webdriver
from selenium.webdriver.chrome.service import Service
from selenium.webdriver.common.by import By
from selenium.webdriver.support.ui import Select, WebDriverWait

ROOT = pathlib.Path(__file__).resolve().parents[2]
BIN = os.environ.get("QUADTUNE_BIN", str(ROOT / "target/release/quadtune"))
SCREENSHOT = pathlib.Path(os.environ.get("PAGE_SCREENSHOT", ROOT / "target/service.png"))
TOKEN = "s3cret-page"
# The job the form submits: the flight suite's roll loop as a cascade (so
# that it has gusts and flight-stack files), a short search.
JOB = {"suite": "flight", "axes": ["roll"], "method": "pso+nm", "budget": "400", "seed": "5",
       "structure": "cascade"}


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    work = tmp_path_factory.mktemp("serve")
    (work / "token").write_text(TOKEN + "\n")
    log_path = work / "serve.log"
    with open(log_path, "w") as log:
        proc = subprocess.Popen(
            [BIN, "serve", "--db", str(work / "jobs.db"), "--addr", "0.0.0.0:0",
             "--token-file", str(work / "token")],
            stderr=log, stdin=subprocess.DEVNULL)
    port = None
    for _ in range(200):
        found = re.search(r"listening on http://\S+:(\d+)", log_path.read_text())
        if found:
            port = int(found.group(1))
            break
        if proc.poll() is not None:
            break
        time.sleep(0.05)
    assert port, f"the server did not start: {log_path.read_text()}"
    yield f"http://127.0.0.1:{port}"
    proc.terminate()
    proc.wait(timeout=20)


def api(server, path, token=TOKEN):
    """GET path of the API with the token: (status, body bytes)."""
    request = urllib.request.Request(server + path)
    if token:
        request.add_header("Authorization", f"Bearer {token}")
    try:
        with urllib.request.urlopen(request, timeout=30) as reply:
            return reply.status, reply.read()
    except urllib.error.HTTPError as e:
        return e.code, e.read()


@pytest.fixture(scope="module")
def browser(tmp_path_factory):
    downloads = tmp_path_factory.mktemp("downloads")
    options = webdriver.ChromeOptions()
    options.binary_location = shutil.which("chromium")
    for arg in ["--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
                "--window-size=1280,1500", "--hide-scrollbars"]:
        options.add_argument(arg)
    options.add_experimental_option("prefs", {
        "download.default_directory": str(downloads),
        "download.prompt_for_download": False,
    })
    driver = webdriver.Chrome(options=options, service=Service(shutil.which("chromedriver")))
    driver.execute_cdp_cmd("Browser.setDownloadBehavior",
                           {"behavior": "allow", "downloadPath": str(downloads)})
    driver.downloads = downloads
    yield driver
    driver.quit()


def wait(driver, what, seconds=60):
    return WebDriverWait(driver, seconds, poll_frequency=0.1).until(lambda d: what(d))


def text_of(driver, css):
    found = driver.find_elements(By.CSS_SELECTOR, css)
    return found[0].text if found else ""


def row(driver, job_id):
    found = driver.find_elements(By.CSS_SELECTOR, f'#jobs tbody tr[data-id="{job_id}"]')
    return found[0] if found else None


def test_the_page_asks_for_its_token_and_keeps_it_for_the_tab(server, browser):
    assert api(server, "/v1/jobs", token=None)[0] == 401, "a read without the token is refused"
    browser.get(server + "/")
    wait(browser, lambda d: "needs its token" in text_of(d, "#token-state"))
    browser.find_element(By.ID, "token").send_keys(TOKEN)
    browser.find_element(By.CSS_SELECTOR, "#login button").click()
    wait(browser, lambda d: "token is set" in text_of(d, "#token-state"))
    assert browser.execute_script("return sessionStorage.getItem('quadtune-token')") == TOKEN
    assert browser.execute_script("return localStorage.length") == 0, "not kept beyond the tab"


def fill(driver, suite, axes, method, budget, seed, structure=""):
    Select(driver.find_element(By.NAME, "scenario")).select_by_value(suite)
    for box in driver.find_elements(By.CSS_SELECTOR, 'input[name="axis"]'):
        if box.is_selected() != (box.get_attribute("value") in axes):
            box.click()
    Select(driver.find_element(By.NAME, "method")).select_by_visible_text(method)
    Select(driver.find_element(By.NAME, "structure")).select_by_value(structure)
    for name, value in [("budget", budget), ("seed", seed)]:
        field = driver.find_element(By.NAME, name)
        field.clear()
        field.send_keys(value)


def submit(driver):
    driver.find_element(By.ID, "go").click()


def test_bad_fields_show_their_errors_beside_them_and_submit_nothing(server, browser):
    fill(browser, "paper", [], "pso+nm", "10000000", "5", "cascade")
    submit(browser)
    wait(browser, lambda d: text_of(d, '.error[data-for="axis"]'))
    axis = text_of(browser, '.error[data-for="axis"]')
    assert axis.startswith("axis:"), axis
    fill(browser, "paper", ["roll"], "pso+nm", "10000000", "5", "cascade")
    submit(browser)
    wait(browser, lambda d: text_of(d, '.error[data-for="budget"]'))
    budget = text_of(browser, '.error[data-for="budget"]')
    assert "more than one job may fly here" in budget, budget
    assert text_of(browser, '.error[data-for="axis"]') == "", "the fixed field's error is gone"
    # Text a number field cannot read ("1e") is refused, not sent as the
    # suite's default budget.
    fill(browser, "paper", ["roll"], "pso+nm", "1e", "5", "cascade")
    submit(browser)
    wait(browser, lambda d: "not a whole number" in text_of(d, '.error[data-for="budget"]'))
    assert json.loads(api(server, "/v1/jobs")[1])["jobs"] == [], "nothing was queued"


def test_a_job_from_the_form_reaches_100_percent_and_says_why_it_stopped(server, browser):
    fill(browser, **JOB)
    submit(browser)
    wait(browser, lambda d: row(d, 1) is not None, 10)
    assert text_of(browser, '.error[data-for="budget"]') == ""
    wait(browser, lambda d: row(d, 1).get_attribute("data-state") == "done", 120)
    bar = row(browser, 1).find_element(By.CSS_SELECTOR, '[role="progressbar"]')
    assert float(bar.get_attribute("aria-valuenow")) == 100.0
    job = json.loads(api(server, "/v1/jobs/1")[1])
    assert job["request"] == {"scenario": "flight", "axis": "roll", "method": "pso+nm",
                              "seed": 5, "budget": 400, "structure": "cascade"}
    p = job["progress"]
    # The search's own record of why it ended, in the gain file.
    file = json.loads(api(server, "/v1/jobs/1/gains")[1])
    # A run's end ("nm restart 2: Solver converged"), not a note ("cmaes
    # design of 25 points: best 3.1", "took pitch's gains: ...").
    runs = re.compile(r"^(pso \d+|nm (polish|restart) \d+|cmaes (\d+ \(population \d+\)|design)): ")
    last = [t for t in file["provenance"]["searches"]["roll"]["termination"] if runs.match(t)][-1]
    want = "budget" if last.endswith("rollout budget spent") else "converged"
    assert p["stopped"] == want, (p, last)
    words = {"budget": "budget spent", "converged": "converged"}[want]
    status = row(browser, 1).find_elements(By.TAG_NAME, "td")[1].text
    assert f"done: {words} after {p['rollouts']} of 400 rollouts" in status, status


def test_the_verdict_comes_first_and_agrees_with_the_gain_file(server, browser):
    file = json.loads(api(server, "/v1/jobs/1/gains")[1])
    s = file["score"]["axes"]["roll"]
    wait(browser, lambda d: d.find_elements(By.CSS_SELECTOR, '#verdicts p[data-axis="roll"]'))
    verdict = browser.find_element(By.CSS_SELECTOR, '#verdicts p[data-axis="roll"]')
    mine, theirs = s["cost"] + s["penalty"], s["paper_cost"] + s["paper_penalty"]
    assert verdict.get_attribute("data-beats") == str(mine < theirs).lower()
    assert f"{mine:.4f} against {theirs:.4f}" in verdict.text, verdict.text
    # The verdict stands before the table of its figures.
    assert browser.execute_script(
        "return document.getElementById('verdicts').compareDocumentPosition("
        "document.getElementById('scores')) & Node.DOCUMENT_POSITION_FOLLOWING") != 0
    why = {r.get_attribute("data-what"): r.find_element(By.CSS_SELECTOR, "td.why").text
           for r in browser.find_elements(By.CSS_SELECTOR, '#scores tr[data-axis="roll"]')}
    # The paper's roll gains break the Ms limit; the line says so, with their Ms.
    assert s["paper_ms"] > 2.0
    assert f"breaks Ms <= 2: {s['paper_ms']:.2f}" in why["penalty"], why["penalty"]
    assert "breaks Ms <= 2" in why["Ms"] and f"ratio {s['ratio']:.3f}" in why["cost"], why


def downloaded(browser, button, name):
    browser.find_element(By.ID, button).click()
    path = browser.downloads / name
    wait(browser, lambda d: path.exists() and path.stat().st_size > 0, 20)
    # Chromium writes NAME.crdownload and renames it when it is whole.
    wait(browser, lambda d: not list(browser.downloads.glob("*.crdownload")), 20)
    return path.read_bytes()


def test_the_gain_file_and_exports_download_as_the_api_serves_them(server, browser):
    assert downloaded(browser, "download-gains", "job-1-gains.json") == api(server, "/v1/jobs/1/gains")[1]
    for button, name, fmt in [("download-px4", "job-1.params", "px4"),
                              ("download-ardupilot", "job-1.parm", "ardupilot")]:
        status, body = api(server, f"/v1/jobs/1/export?format={fmt}")
        assert status == 200, body
        assert downloaded(browser, button, name) == body


def test_the_pictures_labels_are_at_least_11_px_on_screen(server, browser):
    # Every picture loaded (one the suite has not, 404, leaves the page).
    loaded = ("const i = [...document.querySelectorAll('#pictures img')];"
              "return i.length >= 4 && i.every(x => x.complete && x.naturalWidth > 0)")
    wait(browser, lambda d: d.execute_script(loaded), 120)
    shown = browser.find_elements(By.CSS_SELECTOR, "#pictures img")
    kinds = {i.get_attribute("data-kind") for i in shown}
    assert {"step", "gust", "motors", "convergence"} <= kinds, kinds
    for img in shown:
        kind = img.get_attribute("data-kind")
        status, svg = api(server, f"/v1/jobs/1/plots/roll-{kind}.svg")
        assert status == 200
        width = float(re.search(rb'<svg width="(\d+)"', svg).group(1))
        smallest = min(float(f) for f in re.findall(rb'font-size="([0-9.]+)"', svg))
        on_screen = img.rect["width"] / width * smallest
        assert on_screen >= 11.0, f"{kind}: labels {on_screen:.1f} px on screen"
    SCREENSHOT.parent.mkdir(parents=True, exist_ok=True)
    browser.execute_script("window.scrollTo(0, 0)")
    assert browser.save_screenshot(str(SCREENSHOT))


def test_a_running_job_is_cancelled_from_its_row(server, browser):
    fill(browser, "paper", ["roll", "pitch", "yaw", "altitude"], "cmaes+nm", "200000", "1")
    submit(browser)
    wait(browser, lambda d: row(d, 2) is not None and row(d, 2).get_attribute("data-state") == "running", 30)
    wait(browser, lambda d: int(json.loads(api(server, "/v1/jobs/2")[1])["progress"]["rollouts"]) > 0, 60)
    # The row is redrawn at each progress event: find and click at once.
    browser.execute_script(
        "document.querySelector('#jobs tbody tr[data-id=\"2\"] button.cancel').click()")
    wait(browser, lambda d: row(d, 2).get_attribute("data-state") == "cancelled", 120)
    job = json.loads(api(server, "/v1/jobs/2")[1])
    assert (job["state"], job["interrupted"], job["progress"]["stopped"]) == ("cancelled", True, "cancelled")
    assert job["progress"]["rollouts"] < 200000
    status = row(browser, 2).find_elements(By.TAG_NAME, "td")[1].text
    assert status.startswith(f"cancelled after {job['progress']['rollouts']:,} of 200,000 rollouts"), status
    bar = row(browser, 2).find_element(By.CSS_SELECTOR, '[role="progressbar"]')
    assert float(bar.get_attribute("aria-valuenow")) == 100.0
    assert not row(browser, 2).find_elements(By.CSS_SELECTOR, "button.cancel")
    # Newest first.
    ids = [r.get_attribute("data-id") for r in browser.find_elements(By.CSS_SELECTOR, "#jobs tbody tr")]
    assert ids == ["2", "1"], ids

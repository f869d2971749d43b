"""The demo's report.html opened in a real browser: headless Chromium (Debian package
``chromium``) renders it, a screenshot shows every embedded figure where the page puts it, and
Chromium's own network log shows that the page asks for nothing outside itself.

Where ``chromium`` is missing the browser tests skip, except under ``CI=true`` (``.ci/run``
installs the package and sets it), where they fail: CI must really open the page.
"""

import base64
import io
import json
import os
import re
import shutil
import signal
import subprocess
import tempfile

import matplotlib.image
import numpy as np
import pytest

from .test_report import DEMO_PAGE_FIGURES as EXPECTED_FIGURES, PNG_SIGNATURE

WIDTH = 1200  # the window's width in CSS pixels (device scale factor 1: also screen pixels)
TIMEOUT_S = 120  # for one Chromium run; it takes 1-3 s here
# Headless, and no traffic of Chromium's own (updates, sync, field trials): on this machine's
# closed network those connections are refused. Every host name resolves to nothing, so no
# request, whoever makes it, leaves the machine; the network log still records the attempt.
FLAGS = (
    "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
    "--host-resolver-rules=MAP * ~NOTFOUND",
    "--hide-scrollbars", "--force-device-scale-factor=1",
)
# Appended to a copy of the page (never to the page that is screenshot): after the load, where
# the browser put each image and whether it decoded, in document coordinates.
PROBE = """<script>
window.addEventListener("load", function () {
  var out = document.createElement("pre");
  out.id = "layout-probe";
  out.textContent = JSON.stringify({
    height: document.documentElement.scrollHeight,
    width: document.documentElement.scrollWidth,
    images: Array.prototype.map.call(document.images, function (image) {
      var box = image.getBoundingClientRect();
      return {complete: image.complete, natural: [image.naturalWidth, image.naturalHeight],
              left: box.left + window.scrollX + image.clientLeft,
              top: box.top + window.scrollY + image.clientTop,
              width: image.clientWidth, height: image.clientHeight};
    })
  });
  document.body.appendChild(out);
});
</script>"""
DATA_PNG = re.compile(r'<img src="data:image/png;base64,([A-Za-z0-9+/=]+)"')
# every attribute through which HTML can make the browser load something
URL_ATTRIBUTE = re.compile(
    r"""\s(src|href|srcset|action|formaction|poster|data|background|manifest|ping|xlink:href)"""
    r"""\s*=\s*(?:"([^"]*)"|'([^']*)'|([^\s>]+))""", flags=re.IGNORECASE)


def chromium():
    """The browser, or a skip where it is missing; under CI=true a missing browser fails."""
    browser = shutil.which("chromium")
    if browser is not None:
        return browser
    if os.environ.get("CI", "").strip().lower() in {"1", "true", "yes"}:
        pytest.fail("chromium is not installed, and under CI=true the browser test must run: "
                    ".ci/run installs the Debian package chromium")
    pytest.skip("chromium is not installed (Debian package chromium; CI installs it)")


def _stop_group(pid):
    """Kill the process group that the run started (Chromium and the helpers it forked)."""
    try:
        os.killpg(pid, signal.SIGKILL)
    except ProcessLookupError:
        pass


def run_chromium(browser, tmp_path, *args):
    """One Chromium run with a new profile, its network log, and its output. Chromium runs in a
    session of its own, so that on a timeout, and after a normal exit too (its helper
    processes can outlive it briefly), the whole group started here is stopped by its id."""
    profile = tempfile.mkdtemp(prefix="chromium-profile-", dir=tmp_path)
    netlog = os.path.join(profile, "netlog.json")
    command = [browser, *FLAGS, f"--user-data-dir={profile}", f"--log-net-log={netlog}", *args]
    process = subprocess.Popen(command, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        stdout, stderr = process.communicate(timeout=TIMEOUT_S)
    except subprocess.TimeoutExpired:
        _stop_group(process.pid)
        stdout, stderr = process.communicate()
        pytest.fail(f"chromium did not finish in {TIMEOUT_S} s: {stderr[-2000:]}")
    finally:
        _stop_group(process.pid)
    assert process.returncode == 0, f"chromium exited {process.returncode}: {stderr[-2000:]}"
    with open(netlog, encoding="utf-8") as file:
        requests = page_requests(json.load(file))
    return stdout, stderr, requests


def page_requests(netlog):
    """The URLs of the network requests that a page made, from a Chromium network log.

    Chromium's own requests (update checks, sign-in probes: they are in the log even with the
    background-networking flags, and go nowhere with the host resolver rules) have no initiator
    ("not an origin"); a page's have its origin, "null" for a file:// page, and its site in
    their network isolation key."""
    types = netlog["constants"]["logEventTypes"]
    start = types["URL_REQUEST_START_JOB"]
    urls = []
    for event in netlog["events"]:
        params = event.get("params") or {}
        if event["type"] != start or "url" not in params:
            continue
        if params.get("initiator") != "not an origin" \
                or "file://" in params.get("network_isolation_key", ""):
            urls.append(params["url"])
    return urls


def loads_from_outside(page):
    """Whatever in the HTML text could make a browser fetch something: URLs, CSS imports and
    url(), and every loading attribute whose value is not a data: URI or a #fragment."""
    found = re.findall(r"(?i)\b(?:https?|ftp|wss?)://[^\s\"'<>)]*", page)
    found += re.findall(r"(?i)@import[^;]*|url\([^)]*\)", page)
    found += re.findall(r"(?i)<(?:script|link|iframe|frame|object|embed|base|audio|video|source"
                        r"|track)\b[^>]*>|<meta[^>]+http-equiv[^>]*>", page)
    for match in URL_ATTRIBUTE.finditer(page):
        value = next(group for group in match.groups()[1:] if group is not None).strip()
        if not (value.startswith("#") or value.lower().startswith("data:")):
            found.append(match.group(0).strip())
    return found


def gray(image):
    return image[..., :3].mean(axis=-1)


def coarse(image, cells=32):
    """Block means on a cells × cells grid: insensitive to a pixel's shift or rounding."""
    return np.array([[block.mean() for block in np.array_split(row, cells, axis=1)]
                     for row in np.array_split(image, cells, axis=0)])


def assert_not_blank(image, what, min_share=0.01):
    """More than one colour, and at least min_share of the pixels off the commonest one."""
    rgb = np.round(image[..., :3].reshape(-1, 3) * 255).astype(np.uint32)
    colours, counts = np.unique(rgb[:, 0] << 16 | rgb[:, 1] << 8 | rgb[:, 2],
                                return_counts=True)
    off = 1 - counts.max() / counts.sum()
    assert len(colours) > 16 and off >= min_share, \
        f"{what} is blank: {len(colours)} colours, {off:.2%} off the background"


@pytest.fixture(scope="module")
def report_file(demo_output):
    return demo_output[0] / "report.html"


@pytest.fixture(scope="module")
def figures(report_file):
    """The page's embedded PNGs, decoded: (bytes, pixels) in page order."""
    page = report_file.read_text(encoding="utf-8")
    decoded = []
    for data in DATA_PNG.findall(page):
        png = base64.b64decode(data, validate=True)
        assert png.startswith(PNG_SIGNATURE)
        decoded.append((png, matplotlib.image.imread(io.BytesIO(png), format="png")))
    return decoded


def test_every_embedded_figure_decodes_and_is_not_blank(report_file, figures):
    page = report_file.read_text(encoding="utf-8")
    assert len(figures) == page.count("<img") == len(EXPECTED_FIGURES)
    for key, (_, pixels) in zip(EXPECTED_FIGURES, figures):
        assert pixels.ndim == 3 and pixels.shape[2] in (3, 4) and min(pixels.shape[:2]) >= 100
        assert np.isfinite(pixels).all()
        assert_not_blank(pixels, f"figure {key}")


def test_the_page_loads_nothing_from_outside(report_file):
    page = report_file.read_text(encoding="utf-8")
    assert loads_from_outside(page) == []
    # the scan itself finds each kind of load
    leaks = ['<img src="figures/a.png">', "<a href='https://example.org/'>x</a>",
             "<style>@import 'a.css';</style>", '<div style="background: url(a.png)">',
             '<link rel="preconnect" href="#">', "<img srcset=a.png>"]
    assert all(loads_from_outside(leak) for leak in leaks)
    assert loads_from_outside('<a href="#figure-x">x</a><img src="data:image/png;base64,AA==">') \
        == []


@pytest.mark.heavy
def test_page_renders_in_headless_chromium(report_file, figures, tmp_path):
    browser = chromium()
    page = report_file.read_text(encoding="utf-8")

    # 1. the layout: a copy of the page with the probe, its DOM after the load
    probed = tmp_path / "probed.html"
    probed.write_text(page.replace("</body>", PROBE + "</body>"), encoding="utf-8")
    dom, stderr, requests = run_chromium(browser, tmp_path, f"--window-size={WIDTH},1000",
                                         "--dump-dom", probed.as_uri())
    assert requests == [], f"the page asked for {requests}"
    match = re.search(r'<pre id="layout-probe">([^<]*)</pre>', dom)
    assert match, f"no probe output: {stderr[-2000:]}"
    layout = json.loads(match.group(1))
    # the DOM as the browser built it has every figure with its embedded image
    assert len(DATA_PNG.findall(dom)) == len(EXPECTED_FIGURES)
    for key in EXPECTED_FIGURES:
        assert f'id="figure-{key}"' in dom
    images = layout["images"]
    assert len(images) == len(figures)
    for key, image, (_, pixels) in zip(EXPECTED_FIGURES, images, figures):
        assert image["complete"], key
        assert image["natural"] == [pixels.shape[1], pixels.shape[0]], key
        assert image["width"] > 0 and image["height"] > 0, key
    height = layout["height"]
    assert layout["width"] <= WIDTH, f"the page is wider than the window: {layout['width']} px"
    assert 1000 < height < 30000, f"the page is {height} px tall"

    # 2. a screenshot of the page itself, in a window as tall as the page: the layout's width
    # does not depend on the height (no scroll bars, no vh units), so the boxes hold
    screenshot = tmp_path / "report.png"
    _, stderr, requests = run_chromium(browser, tmp_path, f"--window-size={WIDTH},{height}",
                                       f"--screenshot={screenshot}", report_file.as_uri())
    assert requests == [], f"the page asked for {requests}"
    assert screenshot.is_file(), stderr[-2000:]
    shot = matplotlib.image.imread(screenshot)
    assert shot.shape[:2] == (height, WIDTH)
    assert_not_blank(shot, "the screenshot")
    # the title and the tables above the first figure are drawn too
    assert_not_blank(shot[:int(images[0]["top"]) - 20], "the page above the figures", 0.02)

    # 3. each figure, where the page put it, is the embedded PNG as drawn (scaled, if the page
    # is narrower than the figure) and not blank
    for key, image, (_, pixels) in zip(EXPECTED_FIGURES, images, figures):
        left, top = round(image["left"]), round(image["top"])
        crop = shot[top:top + int(image["height"]), left:left + int(image["width"])]
        assert crop.shape[0] > 50 and crop.shape[1] > 50, key
        assert_not_blank(crop, f"figure {key} in the screenshot")
        drawn, embedded = coarse(gray(crop)), coarse(gray(pixels))
        correlation = np.corrcoef(drawn.ravel(), embedded.ravel())[0, 1]
        assert correlation > 0.95, f"figure {key}: the screenshot shows something else " \
                                   f"(correlation {correlation:.3f})"
        assert np.abs(drawn - embedded).max() < 0.1, key


@pytest.mark.heavy
def test_the_network_log_sees_a_page_that_loads_from_outside(tmp_path):
    """The no-request check is not vacuous: a page that asks for an image and a style sheet on
    (unresolvable, .invalid) hosts shows both requests in the log."""
    browser = chromium()
    leak = tmp_path / "leak.html"
    leak.write_text('<!DOCTYPE html><html><head>'
                    '<link rel="stylesheet" href="https://style.invalid/a.css"></head>'
                    '<body><img src="http://figures.invalid/a.png"></body></html>',
                    encoding="utf-8")
    _, _, requests = run_chromium(browser, tmp_path, "--window-size=400,300", "--dump-dom",
                                  leak.as_uri())
    assert "http://figures.invalid/a.png" in requests
    assert "https://style.invalid/a.css" in requests

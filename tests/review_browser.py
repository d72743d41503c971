"""Headless Chromium for the ``kalicalib review`` page: the driver, a server of its own on a
free port, and clicks at image pixels. Used by the browser test and the screenshot script."""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
CHROMEDRIVER = shutil.which("chromedriver")


def missing() -> str | None:
    """Why the browser test cannot run here, or None."""
    if not CHROMIUM or not CHROMEDRIVER:
        return ("Chromium is not installed (apt-get install chromium chromium-driver; "
                ".ci/run does)")
    try:
        import selenium  # noqa: F401
    except ImportError:
        return "selenium is not installed (pip install 'kalicalib[review]')"
    return None


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


@contextlib.contextmanager
def review_server(folder: Path, timeout_s: float = 60.0):
    """``kalicalib review FOLDER`` on a free port; yields its URL, stops it after."""
    port = free_port()
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(
        [str(Path(__file__).resolve().parents[1]), os.environ.get("PYTHONPATH", "")])}
    process = subprocess.Popen([sys.executable, "-m", "kalicalib.cli", "review", str(folder),
                                "--port", str(port)], env=env, stdout=subprocess.PIPE,
                               stderr=subprocess.STDOUT, text=True)
    url = f"http://127.0.0.1:{port}/"
    try:
        deadline = time.time() + timeout_s
        while True:
            if process.poll() is not None:
                raise RuntimeError(f"kalicalib review exited: {process.stdout.read()}")
            try:
                urllib.request.urlopen(url + "api/info", timeout=2).read()
                break
            except OSError:
                if time.time() > deadline:
                    raise
                time.sleep(0.2)
        yield url
    finally:
        process.send_signal(signal.SIGINT)
        try:
            process.wait(timeout=10)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()


@contextlib.contextmanager
def chromium(width: int = 1600, height: int = 1000):
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    options = webdriver.ChromeOptions()
    options.binary_location = CHROMIUM
    for flag in ("--headless=new", "--no-sandbox", "--disable-dev-shm-usage", "--disable-gpu",
                 f"--window-size={width},{height}", "--force-device-scale-factor=1"):
        options.add_argument(flag)
    driver = webdriver.Chrome(service=Service(CHROMEDRIVER), options=options)
    try:
        yield driver
    finally:
        driver.quit()


def wait_for(driver, script: str, timeout_s: float = 30.0):
    """Poll ``script`` (JavaScript returning a value) until it is truthy; returns it."""
    deadline = time.time() + timeout_s
    while True:
        value = driver.execute_script(script)
        if value:
            return value
        if time.time() > deadline:
            raise TimeoutError(f"the page never satisfied: {script}")
        time.sleep(0.1)


def to_viewport(driver, u: float, v: float) -> tuple[int, int]:
    """Viewport px of image px (u, v) on the frame, through the SVG's own transform."""
    a, d, e, f = driver.execute_script(
        "const m = document.getElementById('frame').getScreenCTM();"
        "return [m.a, m.d, m.e, m.f];")
    return int(round(a * u + e)), int(round(d * v + f))


def click_image(driver, u: float, v: float) -> None:
    from selenium.webdriver.common.actions.action_builder import ActionBuilder

    x, y = to_viewport(driver, u, v)
    actions = ActionBuilder(driver)
    actions.pointer_action.move_to_location(x, y).click()
    actions.perform()


def drag_image(driver, from_uv, to_uv) -> None:
    from selenium.webdriver.common.actions.action_builder import ActionBuilder

    (x0, y0), (x1, y1) = to_viewport(driver, *from_uv), to_viewport(driver, *to_uv)
    actions = ActionBuilder(driver)
    pointer = actions.pointer_action
    pointer.move_to_location(x0, y0).pointer_down()
    for k in range(1, 6):
        pointer.move_to_location(round(x0 + (x1 - x0) * k / 5), round(y0 + (y1 - y0) * k / 5))
    pointer.pointer_up()
    actions.perform()


def place_landmarks(driver, names, image_px, drag_last: bool = True) -> None:
    """Pick each landmark from the list and click it at its pixel; the last one is placed
    off by (12, 8) px and dragged into place."""
    for k, (name, (u, v)) in enumerate(zip(names, image_px)):
        driver.execute_script(
            "[...document.querySelectorAll('#landmarks li')]"
            ".find(li => li.dataset.name === arguments[0]).click();", name)
        off = drag_last and k == len(names) - 1
        click_image(driver, u + (12 if off else 0), v + (8 if off else 0))
        try:
            wait_for(driver, "return document.querySelectorAll('#marks .mark').length === "
                             f"{k + 1}", 10)
        except TimeoutError:
            status = driver.execute_script("return document.getElementById('status')"
                                           ".textContent")
            raise AssertionError(f"landmark {name!r} at ({u:.1f}, {v:.1f}) px was not placed "
                                 f"(viewport {to_viewport(driver, u, v)}); the page says "
                                 f"{status!r}") from None
        if off:
            drag_image(driver, (u + 12, v + 8), (u, v))

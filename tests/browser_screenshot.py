"""Screenshots of standalone Meshcat HTML in headless Chromium, for the browser tests
(skipped when ``chromium`` is not on PATH; CI: ``apt-get install -y chromium``)."""

import shutil
import subprocess

import numpy as np
from PIL import Image

CHROMIUM = shutil.which("chromium")
#: The window of every screenshot (width, height) in pixels.
WINDOW = (800, 600)


def screenshot(html, png, tmp_path):
    """Open ``html`` in headless Chromium, save the view at ``png`` and return its pixels as
    a float array (height, width, 3); the animation has played to its end (8 s of virtual
    time) and a fresh profile in ``tmp_path`` keeps the run independent."""
    subprocess.run([CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
                    "--no-first-run", "--disable-background-networking",
                    "--disable-component-update", "--disable-sync",
                    f"--user-data-dir={tmp_path / 'profile'}",
                    f"--window-size={WINDOW[0]},{WINDOW[1]}",
                    "--virtual-time-budget=8000", f"--screenshot={png}", f"file://{html}"],
                   check=True, capture_output=True, timeout=120)
    return np.asarray(Image.open(png).convert("RGB"), dtype=float)


def rendered_dom(html, tmp_path):
    """The page's DOM after its scripts ran with the animation played to its end (8 s of
    virtual time), as HTML text."""
    completed = subprocess.run([CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu",
                                "--no-first-run", "--disable-background-networking",
                                "--disable-component-update", "--disable-sync",
                                f"--user-data-dir={tmp_path / 'dom-profile'}",
                                f"--window-size={WINDOW[0]},{WINDOW[1]}",
                                "--virtual-time-budget=8000", "--dump-dom", f"file://{html}"],
                               check=True, capture_output=True, text=True, timeout=120)
    return completed.stdout

"""The viewer in a real browser (integration tier): Chromium (Debian's ``chromium`` package,
driven by Playwright with ``executable_path=``; no browser is downloaded) opens the served page,
the scene is drawn, screenshots at two slider positions differ (the robot moved), and a
recording plays from its file without a server. Skipped, saying why, without Chromium."""
import io
import os
import shutil
import time

import numpy as np
import pytest
import torch

import torchmanifold as tm

from .conftest import MESH_URDF, sweep

pytestmark = pytest.mark.integration

CHROMIUM = next((p for p in (os.environ.get("TORCHMANIFOLD_CHROMIUM"), shutil.which("chromium"),
                             shutil.which("chromium-browser"), "/usr/bin/chromium")
                 if p and os.path.isfile(p)), None)
ARGS = ["--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader"]


@pytest.fixture(scope="module")
def browser():
    pytest.importorskip("viser", reason="the viz extra is not installed (pip install -e \".[viz]\")")
    pw = pytest.importorskip("playwright.sync_api", reason="playwright is not installed "
                             "(pip install -e \".[dev]\")")
    if CHROMIUM is None:
        pytest.skip("no Chromium installed (apt-get install chromium, or set "
                    "TORCHMANIFOLD_CHROMIUM to its executable)")
    with pw.sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        yield b
        b.close()


def _pixels(png: bytes) -> np.ndarray:
    import imageio.v3 as iio

    return iio.imread(io.BytesIO(png))[..., :3].astype(np.int16)


def _stable_shot(page, clip, differ_from=None, timeout: float = 30.0) -> np.ndarray:
    """A screenshot once the page has settled: two shots 0.5 s apart alike, something drawn
    (the page starts white) and, given ``differ_from``, unlike it (a new pose arrived)."""
    end = time.monotonic() + timeout
    last = _pixels(page.screenshot(clip=clip))
    while True:
        time.sleep(0.5)
        shot = _pixels(page.screenshot(clip=clip))
        drawn = (shot < 200).any(axis=-1).mean() > 0.01
        still = np.abs(shot - last).mean() < 0.01
        new = differ_from is None or np.abs(shot - differ_from).mean() > 0.05
        if (drawn and still and new) or time.monotonic() > end:
            return shot
        last = shot


#: the left part of the page, beside the GUI panel
CLIP = {"x": 0, "y": 160, "width": 450, "height": 440}


def _check_moves(browser, viewer, frames):
    page = browser.new_page(viewport={"width": 800, "height": 600})
    try:
        viewer.set_frame(frames[0])
        page.goto(viewer.url)
        page.wait_for_selector("canvas", timeout=30000)
        first = _stable_shot(page, CLIP)
        assert (first < 200).any(axis=-1).mean() > 0.01, "the scene was not drawn"
        assert first.std() > 5                                  # non-blank
        viewer.set_frame(frames[1])
        second = _stable_shot(page, CLIP, differ_from=first, timeout=15.0)
        assert second.std() > 5
        changed = (np.abs(second - first).sum(-1) > 30).mean()
        assert changed > 0.002, f"the robot did not move on screen ({changed:.4%} changed)"
    finally:
        page.close()


def test_plan_in_the_browser(browser, tmp_path):
    """A real plan on arm3: served, drawn, moved by the slider; its recording plays offline."""
    from torchmanifold.viz import Viewer

    skill = tm.load_skill("arm3_min_norm")
    data = skill.dataset(100, seed=0, progress=False)
    model = tm.fit_manifold(data, d=2, num_kernels=10, seed=0)
    res = tm.geodesic(model, data.q[[0, 3]], data.q[[80, 95]], num_points=15)
    with Viewer(skill.robot) as viewer:
        viewer.show_data(data).show_path(res)
        assert viewer.frame_slider.max == 14
        _check_moves(browser, viewer, (0, 14))
        rec = viewer.record(tmp_path / "plan.html", fps=10)
    page = browser.new_page(viewport={"width": 800, "height": 600})
    try:                               # the recording: a file, no server, no Python
        page.goto(rec.as_uri())
        page.wait_for_selector("canvas", timeout=30000)
        shot = _stable_shot(page, {"x": 0, "y": 0, "width": 800, "height": 540})
        assert (shot < 200).any(axis=-1).mean() > 0.01, "the recording was not drawn"
    finally:
        page.close()


@pytest.mark.parametrize("name", ["kuka", "nao", "mesh"])
def test_robots_in_the_browser(browser, name, tmp_path, monkeypatch):
    from torchmanifold.viz import Viewer

    kw = {}
    if name == "nao":
        pytest.importorskip("qibullet", reason="NAO needs the nao extra")
        robot = tm.load_robot("nao")
    elif name == "mesh":
        robot, kw = tm.Robot.from_urdf(MESH_URDF, "base", "tip"), {"urdf": MESH_URDF}
    else:
        robot = tm.load_robot(name)
    with Viewer(robot, **kw) as viewer:
        viewer.show_path(sweep(robot, b=1, t=5, amplitude=1.5))
        assert viewer.geometry.kind == ("meshes" if name == "mesh" else viewer.geometry.kind)
        _check_moves(browser, viewer, (0, 4))

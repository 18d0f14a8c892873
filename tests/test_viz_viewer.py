"""The web viewer page, loaded in headless Chromium: it holds the robot's links and the clip's frames.

Needs Debian's Chromium (``apt-get install -y chromium``); skipped when it is absent.
"""

from __future__ import annotations

import json
import re
import shutil
import subprocess

import numpy as np
import pytest

from umr_pin.cli import main
from umr_pin.io.result import RetargetResult
from umr_pin.robot.model import RobotModel
from umr_pin.sources.motion import SurfaceMotion
from umr_pin.viz.render import robot_render_mesh
from umr_pin.viz.viewer import joint_link_name, write_viewer

pytest.importorskip("meshcat")
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser") or shutil.which("google-chrome")
needs_chromium = pytest.mark.skipif(CHROMIUM is None, reason="headless Chromium is not installed")


def _load_in_chromium(path) -> dict[str, str]:
    """The data-* attributes of <div id="umr-info"> after the page's scripts ran."""
    cmd = [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
           "--disable-dev-shm-usage", "--no-first-run", "--use-gl=swiftshader", "--enable-unsafe-swiftshader",
           "--virtual-time-budget=3000", "--dump-dom", path.resolve().as_uri()]
    dom = subprocess.run(cmd, capture_output=True, text=True, timeout=120, check=False).stdout
    m = re.search(r'<div id="umr-info"([^>]*)>', dom)
    assert m, "the page did not load (no umr-info element in the DOM)"
    attrs = dict(re.findall(r'data-([a-z]+)="([^"]*)"', m.group(1)))
    return {k: v.replace("&quot;", '"') for k, v in attrs.items()}


@pytest.fixture(scope="module")
def g1():
    return RobotModel.load("g1")


def _clip(g1, T=12):
    qs = np.repeat(g1.set_root_on_floor(g1.neutral())[None], T, axis=0)
    qs[:, 0] += np.linspace(0, 0.3, T)
    qs[:, 7 + g1.joint_index("left_elbow_joint")] = np.linspace(0, 1.2, T)
    return qs


@needs_chromium
def test_page_holds_every_moving_link_and_the_frame_count(g1, tmp_path):
    qs = _clip(g1)
    box = np.array([[x, y, z] for x in (-0.1, 0.1) for y in (-0.2, 0.2) for z in (0.0, 1.7)])
    src = SurfaceMotion(box, np.array([[0, 1, 2]]), None, 30.0, len(qs),
                        lambda ids: np.repeat(box[None], len(ids), axis=0) + 0.01 * ids[:, None, None])
    path = write_viewer(tmp_path / "view.html", g1, qs, 30.0, source=src, ghost_stride=4,
                        rmesh=robot_render_mesh(g1))
    info = _load_in_chromium(path)
    moving = sorted({joint_link_name(g1.model, j) for j in range(1, g1.model.njoints)})
    assert json.loads(info["links"]) == moving  # 29 joint links and the pelvis
    assert int(info["frames"]) == len(qs)
    assert int(info["ghosts"]) == 3  # frames 0, 4, 8
    assert int(info["visibleghosts"]) == 1  # one ghost at a time
    assert float(info["duration"]) == pytest.approx((len(qs) - 1) / 30.0, rel=1e-3)
    name, *pos = json.loads(info["firstlink"])  # the first pose is on screen before the clip plays
    j = next(j for j in range(1, g1.model.njoints) if joint_link_name(g1.model, j) == name)
    g1.forward(qs[0])
    np.testing.assert_allclose(pos, g1.data.oMi[j].translation, atol=1e-5)


@needs_chromium
def test_view_command_writes_a_page_that_loads(g1, tmp_path, capsys):
    qs = _clip(g1, 7)
    RetargetResult(qpos=qs, joint_names=g1.joint_names, fps=30.0, robot_id="g1").save(tmp_path / "clip.npz")
    out = tmp_path / "clip.html"
    assert main(["view", str(tmp_path / "clip.npz"), "--out", str(out)]) == 0
    assert str(out) in capsys.readouterr().out
    info = _load_in_chromium(out)
    assert int(info["frames"]) == 7 and info["ghosts"] == "0"
    assert "pelvis" in json.loads(info["links"])

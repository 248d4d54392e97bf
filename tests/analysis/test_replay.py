"""Meshcat replays: recording, the self-contained replay.html, and loading it in headless Chromium."""

import math

import pytest

from pydrake.geometry import Box
from pydrake.math import RigidTransform
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
from pydrake.multibody.tree import SpatialInertia
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from dnnism_drake.analysis.replay import (add_replay_recorder, find_chromium, save_replay, start_meshcat,
                                          verify_replay_html)
from dnnism_drake.errors import ConfigError
from dnnism_drake.hri.human import HumanConfig, add_human, base_pose_trajectory


@pytest.fixture(scope="module")
def meshcat():
    return start_meshcat()


@pytest.fixture(scope="module")
def replay_file(meshcat, tmp_path_factory):
    builder = DiagramBuilder()
    plant, sg = AddMultibodyPlantSceneGraph(builder, time_step=0.0)
    box = plant.AddRigidBody("box", SpatialInertia.SolidBoxWithMass(1.0, 0.3, 0.3, 0.3))
    plant.RegisterVisualGeometry(box, RigidTransform(), Box(0.3, 0.3, 0.3), "box", [0.8, 0.3, 0.2, 1.0])
    plant.WeldFrames(plant.world_frame(), box.body_frame(), RigidTransform([0.0, 0.0, 0.15]))
    plant.Finalize()
    traj = base_pose_trajectory([0.0, 0.5], [[1.0, -1.0, 0.0, math.pi / 2], [1.0, 0.0, 0.0, math.pi / 2]])
    add_human(builder, sg, HumanConfig(), trajectory=traj)
    replay = add_replay_recorder(builder, sg, meshcat=meshcat, publish_period=1 / 32)
    diagram = builder.Build()
    Simulator(diagram).AdvanceTo(0.5)
    path = save_replay(replay, tmp_path_factory.mktemp("replay") / "replay.html")
    return path


def test_meshcat_serves_localhost_only(meshcat):
    assert meshcat.web_url().startswith("http://localhost:")


def test_replay_html_is_self_contained(replay_file):
    text = replay_file.read_text()
    assert text.lstrip().startswith("<!DOCTYPE html>")
    assert "MeshCat.Viewer" in text and "data:application/octet-binary;base64," in text
    # No network: every script is inline, nothing is fetched from http(s).
    assert "<script src=" not in text and 'src="http' not in text
    assert replay_file.stat().st_size > 100_000


def test_replay_loads_in_headless_chromium(replay_file):
    if find_chromium() is None:
        pytest.skip("chromium is not installed (Debian: apt-get install chromium chromium-driver; CI installs it)")
    report = verify_replay_html(replay_file)
    assert report["errors"] == [], report["errors"]
    assert report["viewer"] and report["webgl"]
    assert report["meshes"] >= 12          # box + 11 human primitives
    assert {"box", "human"} <= set(report["paths"])   # model instance / source names
    assert report["tracks"] >= 6           # animated frames: human body + 4 arm frames + box
    assert report["duration"] == pytest.approx(0.5, abs=1 / 32 + 1e-9)


def test_verify_reports_javascript_errors(tmp_path):
    if find_chromium() is None:
        pytest.skip("chromium is not installed (Debian: apt-get install chromium chromium-driver; CI installs it)")
    bad = tmp_path / "bad.html"
    bad.write_text("<!DOCTYPE html><html><head></head><body><script>undefinedFunction();</script></body></html>")
    report = verify_replay_html(bad, settle_ms=100)
    assert any("undefinedFunction" in e for e in report["errors"])
    assert report["viewer"] is False


def test_verify_missing_file(tmp_path):
    with pytest.raises(ConfigError, match="does not exist"):
        verify_replay_html(tmp_path / "nope.html")

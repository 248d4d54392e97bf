"""The installed environment works offline: optional extras import and do real work."""

import importlib.util
import json
import os
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]

#: Run inside the sandbox: the Panda station of every robot experiment is built from our URDF
#: and simulated; Drake's own package://drake_models (which needs a download) must fail there.
OFFLINE_SCRIPT = r"""
import json, os, socket
import numpy as np
out = {"interfaces": [name for _, name in socket.if_nameindex()]}
if os.environ.get("OFFLINE_CONTROL") == "1":
    # positive control: a remote package cannot be fetched in this sandbox
    from pydrake.multibody.parsing import PackageMap
    try:
        PackageMap().GetPath("drake_models")
        out["drake_models"] = "fetched"
    except Exception as err:
        out["drake_models"] = type(err).__name__ + ": " + str(err).splitlines()[0][:200]
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource
from dnnism_drake.plants.panda.station import PandaConfig, add_panda

def station(gravity):
    b = DiagramBuilder()
    h = add_panda(b, PandaConfig(gravity=gravity, gravity_compensation=False, effort_limits=False,
                                 collision_geometry=False))
    zero = b.AddSystem(ConstantVectorSource(np.zeros(h.nq)))
    b.Connect(zero.get_output_port(), h.actuation_input)
    sim = Simulator(b.Build())
    return h, sim

# gravity off, zero torque, at rest at q_ready: an equilibrium of M qdd + C qd = tau
h, sim = station(False)
sim.AdvanceTo(0.05)
x = h.state_output.Eval(h.plant.GetMyContextFromRoot(sim.get_context()))
out["rest_drift"] = float(np.max(np.abs(x[:h.nq] - h.q_ready)) + np.max(np.abs(x[h.nq:])))
# gravity on, no compensation: v(t)/t -> qdd(0) = M(q0)^-1 tau_g(q0) as t -> 0
h, sim = station(True)
pc = h.plant.GetMyContextFromRoot(sim.get_context())
M = h.plant.CalcMassMatrix(pc)
qdd0 = np.linalg.solve(M, h.plant.CalcGravityGeneralizedForces(pc))
t = 1e-4
sim.AdvanceTo(t)
v = h.state_output.Eval(pc)[h.nq:]
out["fall_rel_err"] = float(np.linalg.norm(v / t - qdd0) / np.linalg.norm(qdd0))
out["qdd0_norm"] = float(np.linalg.norm(qdd0))
print("RESULT " + json.dumps(out))
"""

#: The fallback sandbox: a ``sitecustomize`` that the child Python runs first. (It does not
#: reach the downloader that Drake starts for remote packages, so the positive control, which
#: would really download, runs only under ``unshare -n``.)
SOCKET_PATCH = """
import socket
def _refuse(*args, **kwargs):
    raise OSError("network disabled by the test")
socket.socket.connect = socket.socket.connect_ex = _refuse
socket.create_connection = socket.getaddrinfo = _refuse
"""


def _sandbox(tmp_path):
    """``unshare -n`` (a network namespace with only ``lo``) when it works here, else a
    ``sitecustomize`` that disables ``socket`` in the child interpreter.
    (Drake's DRAKE_ALLOW_NETWORK=none cannot be used: with it, drake 1.51's ``Parser()``
    raises at construction because its default PackageMap names the remote drake_models.)"""
    if shutil.which("unshare") and subprocess.run(["unshare", "-n", "true"], capture_output=True).returncode == 0:
        return ["unshare", "-n"], {"OFFLINE_CONTROL": "1"}
    (tmp_path / "sitecustomize.py").write_text(SOCKET_PATCH)
    path = os.pathsep.join(filter(None, [str(tmp_path), os.environ.get("PYTHONPATH")]))
    return [], {"PYTHONPATH": path}


def test_panda_station_builds_and_simulates_with_no_network(tmp_path):
    """Every robot experiment builds this station; with networking disabled it must load and
    obey its physics. The sandbox is checked to be effective: Drake's own remote
    ``package://drake_models`` cannot be fetched in it, as any model naming it would fail."""
    prefix, env = _sandbox(tmp_path)
    proc = subprocess.run([*prefix, sys.executable, "-c", OFFLINE_SCRIPT], cwd=REPO, capture_output=True,
                          text=True, timeout=300, env={**os.environ, **env})
    assert proc.returncode == 0, proc.stderr[-3000:]
    (line,) = [ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT ")]
    out = json.loads(line[len("RESULT "):])
    if prefix:
        assert out["interfaces"] == ["lo"], out
        assert out["drake_models"].startswith("RuntimeError") and "drake_models" in out["drake_models"], out
    assert out["rest_drift"] <= 1e-12, out                     # an equilibrium stays put
    assert out["qdd0_norm"] > 1.0 and out["fall_rel_err"] < 1e-2, out   # it falls as M^-1 tau_g


@pytest.mark.skipif(importlib.util.find_spec("open3d") is None, reason="vision extra not installed")
def test_open3d_icp_recovers_a_translation():
    import open3d as o3d

    rng = np.random.default_rng(0)
    pts = rng.uniform(-0.2, 0.2, size=(500, 3))
    shift = np.array([0.01, -0.02, 0.015])
    src = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
    dst = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts + shift))
    reg = o3d.pipelines.registration.registration_icp(
        src, dst, 0.05, np.eye(4), o3d.pipelines.registration.TransformationEstimationPointToPoint())
    np.testing.assert_allclose(reg.transformation[:3, 3], shift, atol=1e-6)


@pytest.mark.skipif(importlib.util.find_spec("cv2") is None, reason="vision extra not installed")
def test_opencv_headless_solves_a_pose():
    import cv2

    K = np.array([[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]])
    obj = np.array([[0, 0, 0], [0.1, 0, 0], [0, 0.1, 0], [0.1, 0.1, 0], [0.05, 0.05, 0.05], [0, 0.1, 0.05]])
    rvec = np.array([0.1, -0.2, 0.05])
    tvec = np.array([0.02, -0.01, 1.0])
    img, _ = cv2.projectPoints(obj, rvec, tvec, K, None)
    ok, r, t = cv2.solvePnP(obj, img, K, None, flags=cv2.SOLVEPNP_ITERATIVE)
    assert ok
    np.testing.assert_allclose(t.ravel(), tvec, atol=1e-6)




def test_panda_model_references_no_remote_resource():
    """Our Panda model names no URI at all (no package://, http(s)://, file://) and no mesh
    file: it is primitives only, so parsing it never triggers a download.

    (Drake fetches package://drake_models from the internet on first use; this machine and
    CI are offline, so every station-building test would fail too, but this says why.)
    """
    from dnnism_drake.plants.panda.model import DEFAULT_URDF_PATH, generate_panda_urdf

    texts = [generate_panda_urdf(**options) for options in ({}, {"hand": True})] + [DEFAULT_URDF_PATH.read_text()]
    for text in texts:
        root = ET.fromstring(text)
        elements = list(root.iter())
        assert len(elements) > 100 and root.tag == "robot"
        assert not [e for e in elements if e.tag in ("mesh", "uri")]
        uris = [(e.tag, k, v) for e in elements for k, v in e.attrib.items() if "://" in v or k == "filename"]
        assert not uris, uris[:5]
        assert "package://" not in text   # not even in a comment


def test_rl_extra_is_the_cpu_torch_and_sb3():
    """The ``rl`` extra (installed by ``make test``): torch 2.13.0, the CPU build (a plain ``torch``
    requirement pulls a multi-GB CUDA build), gymnasium and stable-baselines3 working together."""
    torch = pytest.importorskip("torch")
    import gymnasium
    import stable_baselines3  # noqa: F401

    assert torch.__version__.split("+")[0] == "2.13.0", torch.__version__
    assert torch.version.cuda is None, f"a CUDA build of torch is installed ({torch.version.cuda})"
    env = gymnasium.make("Pendulum-v1")
    obs, _ = env.reset(seed=0)
    assert obs.shape == (3,)

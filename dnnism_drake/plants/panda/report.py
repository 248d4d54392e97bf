"""How close the generated model is to the published numbers: M(q) eigenvalue tables.

``python -m dnnism_drake.plants.panda.report`` prints, at the comparison configurations of
panda-parameters §8 (q_ready, q_elbow90, q_A, q_B, q_C), the eigenvalue range of M(q) and
of M(q)^{-1} with and without the reflected rotor inertia, next to the published Drake
measurements (Gaz p-hat set, §8.2), plus diag M(q_ready) and the DH-vs-Drake FK error.
"""

from __future__ import annotations

import numpy as np

from dnnism_drake.plants.panda import parameters as P
from dnnism_drake.plants.panda.kinematics import forward_kinematics


def _plant(reflected_inertia: bool, **kw):
    from pydrake.multibody.plant import MultibodyPlant

    from dnnism_drake.plants.panda.station import PandaConfig, add_panda_model

    plant = MultibodyPlant(0.0)
    mi, _ = add_panda_model(plant, PandaConfig(reflected_inertia=reflected_inertia,
                                               collision_geometry=False, **kw))
    plant.Finalize()
    return plant, mi, plant.CreateDefaultContext()


def eigen_table(configurations: dict | None = None) -> list[dict]:
    """Rows {name, rotor, lam_min, lam_max, cond, inv_min, inv_max, pub_min, pub_max}."""
    configurations = P.COMPARISON_CONFIGURATIONS if configurations is None else configurations
    rows = []
    for rotor in (False, True):
        plant, _, ctx = _plant(rotor)
        published = P.PUBLISHED_EIG_GAZ_ROTOR if rotor else P.PUBLISHED_EIG_GAZ_NO_ROTOR
        for name, q in configurations.items():
            plant.SetPositions(ctx, q)
            lam = np.linalg.eigvalsh(plant.CalcMassMatrix(ctx))
            pub = published.get(name, (np.nan, np.nan))
            rows.append(dict(name=name, rotor=rotor, lam_min=lam[0], lam_max=lam[-1],
                             cond=lam[-1] / lam[0], inv_min=1 / lam[-1], inv_max=1 / lam[0],
                             pub_min=pub[0], pub_max=pub[1]))
    return rows


def fk_error(num: int = 50, seed: int = 0) -> float:
    """Max |T_drake - T_dh| over all link frames and the flange at ``num`` random q."""
    plant, mi, ctx = _plant(True)
    rng = np.random.default_rng(seed)
    err = 0.0
    frames = [plant.GetFrameByName(f"panda_link{i}", mi) for i in range(1, 9)]
    for _ in range(num):
        q = rng.uniform(P.Q_MIN, P.Q_MAX)
        plant.SetPositions(ctx, q)
        for F, T in zip(frames, forward_kinematics(q)):
            X = plant.CalcRelativeTransform(ctx, plant.world_frame(), F).GetAsMatrix4()
            err = max(err, float(np.abs(X - T).max()))
    return err


def planar_inverse_eigen_range(reflected_inertia: bool, num: int = 200, seed: int = 0):
    """(min, max) of eig(M^-1) of the planar variant (q1 = q3 = q5 = q7 = 0, Sec. 6.1.4) over
    ``num`` random (q2, q4, q6) within the limits: the gamma, gamma-bar of Ass. 5.2."""
    plant, _, ctx = _plant(reflected_inertia, locked_joints=[1, 3, 5, 7], locked_positions=[0.0] * 4)
    rng = np.random.default_rng(seed)
    free = np.array([1, 3, 5])
    lo, hi = np.inf, 0.0
    for _ in range(num):
        plant.SetPositions(ctx, rng.uniform(P.Q_MIN[free], P.Q_MAX[free]))
        lam = 1.0 / np.linalg.eigvalsh(plant.CalcMassMatrix(ctx))
        lo, hi = min(lo, lam.min()), max(hi, lam.max())
    return lo, hi


def format_report() -> str:
    lines = ["M(q) eigenvalues [kg m^2] (Gaz p-hat, our URDF) vs published (panda-parameters §8.2)",
             f"{'config':10s} {'rotor':5s} {'lam_min':>9s} {'lam_max':>8s} {'cond':>7s} "
             f"{'eig(M^-1) range':>19s}   published lam_min-lam_max"]
    for r in eigen_table():
        lines.append(
            f"{r['name']:10s} {str(r['rotor']):5s} {r['lam_min']:9.5f} {r['lam_max']:8.4f} "
            f"{r['cond']:7.1f} {r['inv_min']:8.4f} - {r['inv_max']:8.3f}   "
            f"{r['pub_min']:.5g} - {r['pub_max']:.4g}")
    plant, _, ctx = _plant(False)
    plant.SetPositions(ctx, P.Q_READY)
    d = np.diag(plant.CalcMassMatrix(ctx))
    lines.append("diag M(q_ready), no rotor: " + " ".join(f"{v:.4f}" for v in d))
    lines.append("published (§8.2):          " + " ".join(f"{v:.4f}" for v in P.PUBLISHED_DIAG_M_READY_GAZ))
    for rotor in (False, True):
        lo, hi = planar_inverse_eigen_range(rotor)
        lines.append(f"planar 3-DoF variant, rotor={rotor}: eig(M^-1) in [{lo:.4f}, {hi:.3f}] "
                     "over 200 random (q2, q4, q6)")
    lines.append(f"max |T_drake - T_dh| over link1..7 + flange, 50 random q: {fk_error():.2e}")
    return "\n".join(lines)


if __name__ == "__main__":
    print(format_report())

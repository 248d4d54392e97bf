"""Mutation check: break each law on purpose in a scratch copy and show which default tests catch it.

Usage (from the repository root, with the project's interpreter)::

    .venv/bin/python tools/mutation_check.py                 # every mutation, tests/control + tests/networks
    .venv/bin/python tools/mutation_check.py --only psi_cotangent_transposed --tests tests/control
    .venv/bin/python tools/mutation_check.py --list          # the mutations and where they apply

Each mutation is one exact edit of one source line (``old`` must occur exactly once: a default
test, tests/test_mutation_check.py, keeps the table from going stale when the code moves). For
each, the tree tracked by git (plus untracked, not ignored files) is copied to a temporary
folder, the edit is applied there, and pytest runs the default (not slow) tests of ``--tests``
with that copy first on ``sys.path``. A mutation SURVIVES when no test fails; the script exits
1 if any survives. The result is a Markdown table: mutation -> the first failing tests.

Add a mutation here for every law you write (CONTRIBUTING, "Tests that can fail").
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


@dataclasses.dataclass(frozen=True)
class Mutation:
    name: str
    law: str
    path: str
    old: str
    new: str


MUTATIONS = [
    Mutation("phi_law_sign", "sign of the Phi_hat weight law (5.45)-(5.47)",
             "dnnism_drake/control/estimator_math.py",
             "        else:\n            out[:] = g2\n        return out",
             "        else:\n            out[:] = -g2\n        return out"),
    Mutation("psi_law_sign", "sign of the Psi_hat weight law (5.48)-(5.49)",
             "dnnism_drake/control/estimator_math.py",
             "        np.multiply.outer(u_n, g2, out=out)\n        return out",
             "        np.multiply.outer(u_n, g2, out=out)\n        np.negative(out, out=out)\n        return out"),
    Mutation("psi_cotangent_transposed", "Psi_hat cotangent kron(g, u_n) for kron(u_n, g)",
             "dnnism_drake/control/estimator_math.py",
             "        np.multiply.outer(u_n, g2, out=out)",
             "        np.multiply.outer(g2, u_n, out=out)"),
    Mutation("u_for_u_n_in_z", "u instead of u_n in z_hat (5.43)",
             "dnnism_drake/control/dnn_ism_math.py",
             "y2 = predicted_x2_rate(f2, B, un, self._y2)",
             "y2 = predicted_x2_rate(f2, B, v[\"u\"], self._y2)"),
    Mutation("u_r_sign", "sign of u_r (5.44)",
             "dnnism_drake/control/switching_math.py",
             "        np.multiply(sigma, sign * float(rho) / nrm, out=out)",
             "        np.multiply(sigma, -sign * float(rho) / nrm, out=out)"),
    Mutation("projection_off", "the smooth projection (5.54) switched off",
             "dnnism_drake/networks/projection.py",
             "        if hit:\n            tau[sa] = new",
             "        if False:\n            tau[sa] = new"),
    Mutation("w_from_x_ref", "w initialised from x_ref instead of x(t0) (P2)",
             "dnnism_drake/control/dnn_ism_math.py",
             "        if buf[L.i_initialized] == 0.0:\n            sliding.anchor(x, w)",
             "        if buf[L.i_initialized] == 0.0:\n            sliding.anchor(x_ref, w)"),
    Mutation("supervisor_never_switches", "the phase supervisor never switching (t1)",
             "dnnism_drake/control/gains_math.py",
             "        return 2.0, below, below_since, True",
             "        return phase, below, below_since, False"),
    # ---- further laws of the library
    Mutation("gain_5_60_drops_u_n", "(5.60b) without ||u_n||",
             "dnnism_drake/control/gains_math.py",
             "rho2 + period * (k * un_norm + a2) * sigma_norm",
             "rho2 + period * (k + a2) * sigma_norm"),
    Mutation("gain_7_14a_drops_alpha", "(7.14a) without alpha_rho",
             "dnnism_drake/control/gains_math.py",
             "self.c2_lambda_min * float(config.gamma_lo) + float(config.alpha_rho)",
             "self.c2_lambda_min * float(config.gamma_lo)"),
    Mutation("gain_9_22_leak_sign", "(9.22) leak sign flipped",
             "dnnism_drake/control/gains_math.py",
             "    sgn = 1.0 if s > 0.0 else (-1.0 if s < 0.0 else 0.0)",
             "    sgn = -1.0 if s > 0.0 else (1.0 if s < 0.0 else 0.0)"),
    Mutation("blf_error_sign", "BLF error with eps^2 + ||sigma||^2",
             "dnnism_drake/control/estimator_math.py",
             "np.multiply(sigma, self._half_factor / (self._eps2 - s2), out=out)",
             "np.multiply(sigma, self._half_factor / (self._eps2 + s2), out=out)"),
    Mutation("premultiplier_not_transposed", "P C2^T e for P^T C2^T e (9.19)",
             "dnnism_drake/control/estimator_math.py",
             "            g2 = premultiplier.T @ g2",
             "            g2 = premultiplier @ g2"),
    Mutation("mode_reset_inverted", "sigma re-anchored while the mode is unchanged",
             "dnnism_drake/control/dnn_ism_math.py",
             "if self.mode_port and float(mode[0]) != buf[L.i_mode_prev]:",
             "if self.mode_port and float(mode[0]) == buf[L.i_mode_prev]:"),
    Mutation("nominal_5_73_feedforward_sign", "(5.73) with +x2*'",
             "dnnism_drake/control/nominal_math.py",
             "    np.subtract(xdot2_ref, r, out=r)",
             "    np.add(xdot2_ref, r, out=r)"),
    Mutation("nominal_5_71_sign", "(5.71) without its leading minus",
             "dnnism_drake/control/nominal_math.py",
             "        out[0] = -num / den",
             "        out[0] = num / den"),
    Mutation("lowpass_gain", "average-control filter (5.68) with a for 1 - a",
             "dnnism_drake/control/switching_math.py",
             "    u_av += (1.0 - a) * u_r",
             "    u_av += a * u_r"),
    Mutation("w_integrates_backwards", "w_{k+1} = w_k - Ts (...)",
             "dnnism_drake/control/sliding_math.py",
             "        tmp *= self.period\n        w += tmp",
             "        tmp *= self.period\n        w -= tmp"),
    Mutation("observer_7_10_injection_sign", "(7.10) with + B(x_hat) v_n",
             "dnnism_drake/control/sliding_math.py",
             "    y2 -= B_xhat @ np.asarray(v_n, dtype=float)",
             "    y2 += B_xhat @ np.asarray(v_n, dtype=float)"),
    Mutation("observer_7_10_input_mismatch_sign", "(7.10) with -(B(x) - B(x_hat)) u",
             "dnnism_drake/control/sliding_math.py",
             "        y2 += (B_x - B_xhat) @ np.asarray(u, dtype=float)",
             "        y2 -= (B_x - B_xhat) @ np.asarray(u, dtype=float)"),
    Mutation("reference_jump_never", "the reference-jump reset never firing",
             "dnnism_drake/control/sliding_math.py",
             "    return math.sqrt(float(d @ d)) > threshold",
             "    return False"),
    # ---- Chapter 6 blocks (issue 8, groundwork)
    Mutation("r9_input_radius", "(6.56) tightened input ball with 1 - rho2",
             "dnnism_drake/control/cbf_math.py",
             "    return (u_bar - rho1) / (1.0 + rho2)",
             "    return (u_bar - rho1) / (1.0 - rho2)"),
    Mutation("barrier_sign", "superellipse barrier r^p + sum (x - c)^p",
             "dnnism_drake/control/cbf_math.py",
             "    return radius ** p - float(dp1 @ d), -p * dp1",
             "    return radius ** p + float(dp1 @ d), -p * dp1"),
    Mutation("mode_threshold_non_strict", "delta_a of (6.6) with <= d*",
             "dnnism_drake/control/constraints_math.py",
             "        return 1.0 if d_c < d_star else 0.0",
             "        return 1.0 if d_c <= d_star else 0.0"),
    Mutation("safe_state_readings_swapped", "safe state reading A and B swapped (spec-ch6 §3.5)",
             "dnnism_drake/control/constraints_math.py",
             '    base = geom.q_c if reading == "A" else np.asarray(q, dtype=float)',
             '    base = geom.q_c if reading == "B" else np.asarray(q, dtype=float)'),
    Mutation("mpc_tightening_horizon", "x1 tightening N Ts varsigma instead of (N - 1) Ts varsigma",
             "dnnism_drake/control/mpc_math.py",
             "np.full(m, (int(horizon) - 1) * float(period) * float(varsigma))",
             "np.full(m, int(horizon) * float(period) * float(varsigma))"),
    # ---- Chapter 6 (issue 8)
    Mutation("selector_strict_reversed", "selector (6.37) delta = 1 when ||sigma|| > varsigma",
             "dnnism_drake/control/mpc_math.py",
             "    return 1.0 if sigma_norm <= varsigma else 0.0",
             "    return 1.0 if sigma_norm > varsigma else 0.0"),
    Mutation("mpc_kkt_schur_sign", "KKT shortcut z = +H^-1 (g + A' lambda)",
             "dnnism_drake/control/mpc_math.py",
             "                return np.concatenate([-hi * (g[:k] + Ae.T.dot(lam)), np.zeros(self.nx)])",
             "                return np.concatenate([hi * (g[:k] + Ae.T.dot(lam)), np.zeros(self.nx)])"),
    Mutation("ecbf_drift_sign", "exponential CBF row with +f instead of -f",
             "dnnism_drake/control/cbf_math.py",
             "        return s * B[self.accel_row], -k1 * hd - k0 * h - s * float(f[self.accel_row]), h",
             "        return s * B[self.accel_row], -k1 * hd - k0 * h + s * float(f[self.accel_row]), h"),
    Mutation("avoidance_error_sign", "avoidance law on q_s - q instead of q - q_s",
             "dnnism_drake/control/constraints_math.py",
             "        e[:m] = x[:m] - x_s[:m]",
             "        e[:m] = x_s[:m] - x[:m]"),
    Mutation("dual_active_set_step_sign", "Goldfarb-Idnani partial step lam + t rr instead of lam - t rr",
             "dnnism_drake/control/cbf_math.py",
             "                lam = lam - t * rr",
             "                lam = lam + t * rr"),
    # ---- Chapter 7-8 and the sliding-mode family (issue 9)
    Mutation("sta_sqrt", "super-twisting |sigma|^(1/2) replaced by |sigma|",
             "dnnism_drake/control/super_twisting_math.py",
             "* np.sqrt(np.abs(s)) * np.sign(s)", "* np.abs(s) * np.sign(s)"),
    Mutation("sta_integral_sign", "super-twisting v' = +k2 sign(sigma)",
             "dnnism_drake/control/super_twisting_math.py",
             "v_next = np.asarray(v, dtype=float) - float(period)", "v_next = np.asarray(v, dtype=float) + float(period)"),
    Mutation("levant_power", "Levant differentiator power 1/(p+1) instead of p/(p+1)",
             "dnnism_drake/control/differentiator_math.py",
             "np.abs(e) ** (p / (p + 1.0))", "np.abs(e) ** (1.0 / (p + 1.0))"),
    Mutation("levant_taylor", "Livne-Levant Taylor term Ts^l instead of Ts^l / l!",
             "dnnism_drake/control/differentiator_math.py",
             "Ts ** ell / math.factorial(ell) * z[j + ell]", "Ts ** ell * z[j + ell]"),
    Mutation("sosm_switching_sign", "(8.25) w = -alpha sign(...)",
             "dnnism_drake/observers/sosm_math.py",
             "    return np.asarray(alpha, dtype=float) * np.sign(",
             "    return -np.asarray(alpha, dtype=float) * np.sign("),
    Mutation("uio_vr_sign", "observer injection (7.4) with the controller's sign (P7-6)",
             "dnnism_drake/observers/uio_math.py",
             "unit_vector(sig, rho, vr, sign=1.0, norm=s_norm)", "unit_vector(sig, rho, vr, sign=-1.0, norm=s_norm)"),
    Mutation("uio_drift_reading_A", "reading A of (7.8) with d = 0",
             "dnnism_drake/observers/uio_math.py",
             "                d = phi\n", "                d = self._zero_n\n"),
    Mutation("uio_fault_estimate_swapped", "fault estimate B(x_hat)^-1 B(x) v_eq instead of B(x)^-1 B(x_hat) v_eq",
             "dnnism_drake/observers/uio_math.py",
             "return np.linalg.solve(B_x, B_xhat @", "return np.linalg.solve(B_xhat, B_x @"),
    # ---- Chapter 8 groundwork (issue 10)
    Mutation("id_pd_position_error_sign", "inverse-dynamics PD y with Kp (q - q_des)",
             "dnnism_drake/observers/residual_math.py",
             "+ np.asarray(kp, dtype=float) * (np.asarray(q_des, dtype=float) - q))",
             "+ np.asarray(kp, dtype=float) * (q - np.asarray(q_des, dtype=float)))"),
    Mutation("acceleration_from_torque_bias_sign", "y = M^-1 (tau + n)",
             "dnnism_drake/observers/residual_math.py",
             "rhs = np.asarray(tau, dtype=float) - np.asarray(n, dtype=float)",
             "rhs = np.asarray(tau, dtype=float) + np.asarray(n, dtype=float)"),
    Mutation("bank_reduced_amplitude", "(8.26) alpha_r = F instead of alpha - F",
             "dnnism_drake/observers/bank.py",
             "            alpha_r = alpha - F\n", "            alpha_r = F\n"),
    Mutation("drl_correction_sign", "(8.19) q_c = q_meas + f_s delta_q_hat",
             "dnnism_drake/observers/drl_math.py",
             "np.subtract(q_meas, out, out=out)", "np.add(q_meas, out, out=out)"),
    Mutation("drl_actor_relu", "actor hidden activation |h| instead of ReLU",
             "dnnism_drake/observers/drl_math.py",
             "np.maximum(h, w._zeros[k], out=h)", "np.abs(h, out=h)"),
    Mutation("boundary_layer_law_unused", "SmcBaseline law='boundary_layer' running the relay",
             "dnnism_drake/control/smc.py",
             "            discrete_state.set_value(self._u_state, boundary_layer(sigma, self._rho0, self.eps_bl))",
             "            discrete_state.set_value(self._u_state, smc_law(sigma, self.rho))"),
    Mutation("fault_entry_joint_shift", "FaultEntry on joint i-1 instead of i (1-based joints)",
             "dnnism_drake/faults/profiles.py",
             "return FaultTerm(kind=self.shape, amplitude=_joint(int(num_joints), int(self.joint), float(self.amplitude)),",
             "return FaultTerm(kind=self.shape, amplitude=_joint(int(num_joints), max(1, int(self.joint) - 1), "
             "float(self.amplitude)),"),
    Mutation("fd_loop_pd_on_q_meas", "Fig. 8.2: the PD reads q_meas instead of the corrected q_c (8.20)",
             "dnnism_drake/loops/fault_diagnosis.py",
             "    b.Connect(q_c, ctrl.GetInputPort(\"q\"))",
             "    b.Connect(q_meas, ctrl.GetInputPort(\"q\"))"),
    Mutation("fd_loop_bank_on_q_meas", "Fig. 8.2: the UIO bank reads q_meas instead of q_c",
             "dnnism_drake/loops/fault_diagnosis.py",
             "        b.Connect(q_c, bank.GetInputPort(\"q_c\"))",
             "        b.Connect(q_meas, bank.GetInputPort(\"q_c\"))"),
    Mutation("fd_tcp_offset_transposed", "p_e offset rotated by R^T instead of R",
             "dnnism_drake/loops/fault_diagnosis.py",
             "        return T[:3, :3] @ self.offset + T[:3, 3]",
             "        return T[:3, :3].T @ self.offset + T[:3, 3]"),
    Mutation("fd_sensor_error_sign", "sensor-fault error delta_q_hat + delta_q in the metrics",
             "dnnism_drake/loops/fault_diagnosis.py",
             "(\"sensor\", s_on, sensor_window_start, run.delta_q_hat - run.delta_q,",
             "(\"sensor\", s_on, sensor_window_start, run.delta_q_hat + run.delta_q,"),
    Mutation("rl_reward_squared", "(8.17) reward -||.||^2 instead of -||.||_2",
             "dnnism_drake/rl/sensor_fault_env.py",
             "return -np.linalg.norm(fault_bound * a - np.asarray(delta, dtype=float), axis=-1)",
             "return -np.linalg.norm(fault_bound * a - np.asarray(delta, dtype=float), axis=-1) ** 2"),
    Mutation("rl_fault_subtracted", "(8.5a) q_meas = q - delta_q in the training observation",
             "dnnism_drake/rl/sensor_fault_env.py",
             "q_meas = bank.q[i] + delta + rng.uniform(",
             "q_meas = bank.q[i] - delta + rng.uniform("),
    Mutation("rl_stats_drop_fault_variance", "observation std without the fault's variance",
             "dnnism_drake/rl/trajectory_bank.py",
             "var_q = q.var(axis=0) + fault_bound ** 2 / 3.0 + noise_amplitude ** 2 / 3.0",
             "var_q = q.var(axis=0) + noise_amplitude ** 2 / 3.0"),
    Mutation("rl_reference_velocity_no_omega", "sinusoid reference q_dot* without the factor omega",
             "dnnism_drake/rl/trajectory_bank.py",
             "return q, np.sum(A * w * np.cos(arg), axis=1)",
             "return q, np.sum(A * np.cos(arg), axis=1)"),
    Mutation("rl_export_drops_bias", "actor export without the biases",
             "dnnism_drake/rl/training.py",
             "                           m.bias.detach().cpu().double().numpy().copy()))",
             "                           0.0 * m.bias.detach().cpu().double().numpy()))"),
    Mutation("rl_supervised_target_unscaled", "supervised loss on pi(s) instead of fault_bound * pi(s)",
             "dnnism_drake/rl/training.py",
             "loss = torch.linalg.vector_norm(env_config.fault_bound * mu(X[idx]) - Y[idx], dim=1).mean()",
             "loss = torch.linalg.vector_norm(mu(X[idx]) - Y[idx], dim=1).mean()"),
    # ---- Chapter 9: the handover
    Mutation("ho_error_sign", "(9.11) e_pos = p_e - p_h* (the OCR's current - desired)",
             "dnnism_drake/hri/handover_math.py",
             "    e[:3] = np.asarray(p_star, dtype=float).reshape(3) - np.asarray(p_e, dtype=float).reshape(3)",
             "    e[:3] = np.asarray(p_e, dtype=float).reshape(3) - np.asarray(p_star, dtype=float).reshape(3)"),
    Mutation("ho_orientation_frame", "(9.12) omega left in the EE frame (no R_e)",
             "dnnism_drake/hri/handover_math.py",
             "    return alpha * (R_e @ omega)",
             "    return alpha * omega"),
    Mutation("ho_relative_rotation_swapped", "(9.12) R_e R_h^T instead of R_e^T R_h",
             "dnnism_drake/hri/handover_math.py",
             "    alpha, omega = axis_angle(R_e.T @ np.asarray(R_h, dtype=float))",
             "    alpha, omega = axis_angle(R_e @ np.asarray(R_h, dtype=float).T)"),
    Mutation("ho_axis_angle_sign", "Algorithm 4 axis of R^T",
             "dnnism_drake/hri/handover_math.py",
             "    return alpha, v / sn\n\n\ndef rodrigues",
             "    return alpha, -v / sn\n\n\ndef rodrigues"),
    Mutation("ho_imu_order", "(9.10) Rz Ry Rx instead of Rx Ry Rz",
             "dnnism_drake/hri/handover_math.py",
             "    return np.asarray(R0, dtype=float) @ rot_x(a[0]) @ rot_y(a[1]) @ rot_z(a[2])",
             "    return np.asarray(R0, dtype=float) @ rot_z(a[2]) @ rot_y(a[1]) @ rot_x(a[0])"),
    Mutation("ho_jt_transpose_dropped", "(9.13) q - kappa J^T e (the divergent sign)",
             "dnnism_drake/hri/handover_math.py",
             "    return np.asarray(q, dtype=float) + float(kappa) * (np.asarray(J, dtype=float).T @ np.asarray(e, dtype=float))",
             "    return np.asarray(q, dtype=float) - float(kappa) * (np.asarray(J, dtype=float).T @ np.asarray(e, dtype=float))"),
    Mutation("ho_clik_no_clip", "integrated reference not clipped to the joint limits",
             "dnnism_drake/hri/handover_math.py",
             "    return np.clip(step, q_min, q_max)",
             "    return step"),
    Mutation("ho_jacobian_blocks_unswapped", "Drake [J_w; J_v] used as [J_p; J_o] (P2)",
             "dnnism_drake/hri/handover_math.py",
             "    return np.vstack([J[3:6], J[0:3]])",
             "    return np.vstack([J[0:3], J[3:6]])"),
    Mutation("ho_grasp_ignores_availability", "grasp without an available object",
             "dnnism_drake/hri/handover_math.py",
             "            if available and e_norm < config.eps_e:",
             "            if e_norm < config.eps_e:"),
    Mutation("ho_release_no_count", "release does not count the handover",
             "dnnism_drake/hri/handover_math.py",
             "            s[N_DONE] += 1.0",
             "            s[N_DONE] += 0.0"),
    Mutation("ho_next_object_no_delay", "next object available at the release (no delay)",
             "dnnism_drake/hri/handover_math.py",
             "        s[HumanState.T_AVAIL] = t + presentation.delay_after_release if i < n else np.inf",
             "        s[HumanState.T_AVAIL] = t if i < n else np.inf"),
    Mutation("ho_payload_com_no_tcp", "payload CoM without the TCP offset",
             "dnnism_drake/hri/handover.py",
             "        com = np.array([0.0, 0.0, self._tcp + float(obj.com_offset)])",
             "        com = np.array([0.0, 0.0, float(obj.com_offset)])"),
    Mutation("ho_payload_never_attached", "the payload manager never attaches the object",
             "dnnism_drake/hri/handover.py",
             "        self._body.SetSpatialInertiaInBodyFrame(plant_context, self.spatial_inertia(obj))",
             "        pass"),
    Mutation("ho_reference_stale_on_reach", "integrated r not reset to q when REACH is entered",
             "dnnism_drake/hri/handover.py",
             "        return q.copy() if entering else s[:self._n].copy()",
             "        return s[:self._n].copy() if s[self._n + 1] > 0.5 else q.copy()"),
    Mutation("ergo_cost_sign", "RULA-like cost J with theta + n for theta - n (§5.10)", "dnnism_drake/hri/ergonomics_math.py",
             "    d = np.asarray(theta) - np.asarray(neutral, dtype=float)",
             "    d = np.asarray(theta) + np.asarray(neutral, dtype=float)"),
    Mutation("ergo_cost_weights_unsquared", "J weights 1/s for 1/s^2", "dnnism_drake/hri/ergonomics_math.py",
             "    return 1.0 / (s * s)", "    return 1.0 / s"),
    Mutation("ergo_elbow_sign", "arm FK: elbow flexion bending backwards", "dnnism_drake/hri/ergonomics_math.py",
             "    R_f = R_u @ rot_y(-th[3])", "    R_f = R_u @ rot_y(th[3])"),
    Mutation("ergo_no_yaw", "arm FK without the facing direction R_bh", "dnnism_drake/hri/ergonomics_math.py",
             "    R_bh = arm.R_bh\n", "    R_bh = np.eye(3)\n"),
    Mutation("ergo_reach_sign", "reachability margin sign", "dnnism_drake/hri/ergonomics_math.py",
             "    return float(radius) ** 2 - np.sum(d * d)", "    return np.sum(d * d) - float(radius) ** 2"),
    Mutation("ergo_torso_no_dy", "torso distance without its y component", "dnnism_drake/hri/ergonomics_math.py",
             "    return dx * dx + dy * dy + dz * dz", "    return dx * dx + dz * dz"),
    Mutation("ergo_drop_reach", "reachability constraint dropped", "dnnism_drake/hri/ergonomics.py",
             "em.reach_margin(p, self.bounds.reach_center, self.bounds.reach_radius) >= 0.0)",
             "em.reach_margin(p, self.bounds.reach_center, self.bounds.reach_radius) >= -100.0)"),
    Mutation("ergo_drop_torso", "torso clearance dropped", "dnnism_drake/hri/ergonomics.py",
             "np.array([self.bounds.torso_clearance ** 2]),", "np.array([0.0]),"),
    Mutation("ergo_keep_worst", "the worst feasible restart kept", "dnnism_drake/hri/ergonomics.py",
             "if best is None or c < best[\"cost\"]:", "if best is None or c > best[\"cost\"]:"),
    Mutation("ergo_no_feasibility_check", "unconverged/infeasible restarts accepted", "dnnism_drake/hri/ergonomics.py",
             "if res.is_success() and viol <= self.config.feasibility_tolerance:", "if True:"),
    Mutation("ergo_default_p_not_fixed", "cost_default computed with p free", "dnnism_drake/hri/ergonomics.py",
             "            self._p_box.evaluator().set_bounds(p_fixed, p_fixed)",
             "            self._p_box.evaluator().set_bounds(self._p_lower_free, self._p_upper_free)"),
    Mutation("ergo_ik_no_orientation", "TCP IK without the z-down constraint", "dnnism_drake/hri/ergonomics.py",
             "    if max_tilt_deg >= 0.0:\n        ik.AddAngle", "    if False:\n        ik.AddAngle"),
    Mutation("ergo_ik_loose_box", "TCP IK position box 10x wider", "dnnism_drake/hri/ergonomics.py",
             "    half = IK_MARGIN * float(position_tolerance) / math.sqrt(3.0)",
             "    half = 10.0 * float(position_tolerance) / math.sqrt(3.0)"),
    Mutation("ergo_ik_ok_always", "TCP IK check always ok", "dnnism_drake/hri/ergonomics.py",
             "        ok = bool(res.is_success() and err <= position_tolerance + 1e-9 and in_limits",
             "        ok = bool(True or res.is_success() and err <= position_tolerance + 1e-9 and in_limits"),
    Mutation("ergo_min_height_dropped", "p_z >= min_height dropped", "dnnism_drake/hri/ergonomics.py",
             "        self._p_lower_free = np.array([-np.inf, -np.inf, self.bounds.min_height])",
             "        self._p_lower_free = np.array([-np.inf, -np.inf, -np.inf])"),
    # ---- Chapter 10: the avoidance law and the scripted human
    Mutation("apf_velocity_sign", "sign of the repulsive velocity (10.11)", "dnnism_drake/control/avoidance_math.py",
             "    return (mag / dist) * d", "    return -(mag / dist) * d"),
    Mutation("apf_velocity_no_inv_sq", "(10.11) without 1/Lambda^2", "dnnism_drake/control/avoidance_math.py",
             "    mag = eta * (1.0 / lam - 1.0 / lambda0) / lam**2", "    mag = eta * (1.0 / lam - 1.0 / lambda0)"),
    Mutation("apf_potential_no_half", "(10.10) without 1/2", "dnnism_drake/control/avoidance_math.py",
             "    return 0.5 * eta * (1.0 / lam - 1.0 / lambda0) ** 2", "    return eta * (1.0 / lam - 1.0 / lambda0) ** 2"),
    Mutation("point_jacobian_columns_not_zeroed", "(10.12) columns after k not zero", "dnnism_drake/control/avoidance_math.py",
             "    for i in range(k):", "    for i in range(NUM_JOINTS):"),
    Mutation("point_jacobian_lever_arm", "(10.13) z_i x p_r for z_i x (p_r - p_i)", "dnnism_drake/control/avoidance_math.py",
             "        J[:3, i] = np.cross(z, p_r - p)", "        J[:3, i] = np.cross(z, p_r)"),
    Mutation("hand_link_k6", "flange/hand/TCP moved by 6 joints", "dnnism_drake/control/avoidance_math.py",
             "    return min(_check_link(link_index), NUM_JOINTS)", "    return min(_check_link(link_index), NUM_JOINTS - 1)"),
    Mutation("flag_le_lambda0", "flag for Lambda <= lambda0", "dnnism_drake/control/avoidance_math.py",
             "    return lam < lambda0\n", "    return lam <= lambda0\n"),
    Mutation("avoid_gamma_dropped", "(10.14) without gamma", "dnnism_drake/control/avoidance_math.py",
             "    q_av = q + cap_step(gamma * qdot, dq_max)", "    q_av = q + cap_step(qdot, dq_max)"),
    Mutation("avoid_angular_rows_dropped", "(10.14) J_p^+ v for J^+ [v; 0]", "dnnism_drake/control/avoidance_math.py",
             "        A, w = J, np.r_[v, 0.0, 0.0, 0.0]", "        A, w = J[:3], v"),
    Mutation("cap_clips_per_joint", "Delta q_max clips per joint", "dnnism_drake/control/avoidance_math.py",
             "        return dq * (dq_max / m)", "        return np.clip(dq, -dq_max, dq_max)"),
    Mutation("no_joint_limit_clamp", "q_av not clamped", "dnnism_drake/control/avoidance_math.py",
             "        q_av = np.clip(q_av, lo, hi)", "        q_av = q_av"),
    Mutation("q_star_q_instead_of_q_d", "q* = q when delta = 0", "dnnism_drake/control/avoidance_math.py",
             "        return np.asarray(config.q_d, dtype=float).copy(), False", "        return np.asarray(q, dtype=float).copy(), False"),
    Mutation("ref_counter_not_incremented", "reference counter frozen", "dnnism_drake/control/avoidance.py",
             "            s[n + 1] += 1.0", "            s[n + 1] += 0.0"),
    Mutation("ref_counter_every_frame", "reference counter every frame", "dnnism_drake/control/avoidance.py",
             "        if not np.array_equal(q_star, s[:n]):", "        if True:"),
    Mutation("script_speed_inverted", "move time rate*speed", "dnnism_drake/hri/script_math.py",
             "    T = path_rate(height, pose0, pose1, track) / speed", "    T = path_rate(height, pose0, pose1, track) * speed"),
    Mutation("script_smooth_factor", "smooth profile without 1.5", "dnnism_drake/hri/script_math.py",
             '    return 1.5 * T if profile == "smooth" else T', "    return T"),
    Mutation("scenario_a_stops_behind_the_tcp", "(a) stop behind the TCP", "dnnism_drake/hri/script.py",
             '    stop = sm.base_for_hand(height_m, p_e + [stop_distance, 0.0, 0.0], math.pi, arms, "r")',
             '    stop = sm.base_for_hand(height_m, p_e - [stop_distance, 0.0, 0.0], math.pi, arms, "r")'),
    Mutation("scenario_c_torso_axis", "(c) torso axis at torso_distance", "dnnism_drake/hri/script.py",
             "    y = torso_distance + d.torso_radius", "    y = torso_distance"),
    # ---- Chapter 10: perception
    Mutation('perception_rf_filter_off', '(10.8) without r_f', 'dnnism_drake/vision/perception_math.py',
             '    return d >= radius',
             '    return np.ones(P.shape[0], dtype=bool)'),
    Mutation('perception_crop_flipped', 'workspace crop inverted', 'dnnism_drake/vision/perception_math.py',
             '    keep = (z > config.crop_z_min_m) & (z < config.crop_z_max_m)',
             '    keep = (z < config.crop_z_min_m) | (z > config.crop_z_max_m)'),
    Mutation('perception_crop_radius_wrong_axes', 'radial crop over x, z', 'dnnism_drake/vision/perception_math.py',
             '    keep &= P[:, 0] ** 2 + P[:, 1] ** 2 < config.crop_radius_m ** 2',
             '    keep &= P[:, 0] ** 2 + P[:, 2] ** 2 < config.crop_radius_m ** 2'),
    Mutation('perception_camera_pose_inverted', 'K^c mapped with X_BC^-1', 'dnnism_drake/vision/perception_math.py',
             '    P = P @ T[:3, :3].T + T[:3, 3]',
             '    P = (P - T[:3, 3]) @ T[:3, :3]'),
    Mutation('perception_link0_not_excluded', 'link 0 in the closest pair', 'dnnism_drake/vision/perception_math.py',
             '    cand = np.flatnonzero(~np.isin(robot.labels, np.asarray(list(excluded_links), dtype=np.int64)))',
             '    cand = np.arange(robot.labels.size)'),
    Mutation('perception_nearest_bound_too_tight', 'closest-pair bound below the true minimum', 'dnnism_drake/vision/perception_math.py',
             '        bound = min(bound, ub * (1.0 + 1e-9) + 1e-12)',
             '        bound = min(bound, 0.9 * ub)'),
    Mutation('perception_noise_linear_in_z', 'axial noise linear in z', 'dnnism_drake/vision/perception_math.py',
             '    return config.sigma_const_m + config.sigma_quad_per_m * (z - config.sigma_quad_offset_m) ** 2',
             '    return config.sigma_const_m + config.sigma_quad_per_m * (z - config.sigma_quad_offset_m)'),
    Mutation('perception_noise_not_per_frame', 'one noise draw for every frame', 'dnnism_drake/vision/perception_math.py',
             '    return np.random.default_rng([int(seed), int(frame_index)])',
             '    return np.random.default_rng([int(seed)])'),
    Mutation('perception_quantize_floor', 'depth quantised by floor', 'dnnism_drake/vision/perception_math.py',
             '    return _ladder_inverse(np.rint(_ladder(z, config)), config)',
             '    return _ladder_inverse(np.floor(_ladder(z, config)), config)'),
    Mutation('perception_edge_nan_not_edge', 'invalid neighbours not edges', 'dnnism_drake/vision/perception_math.py',
             '        rows = ~(np.abs(zz[1:, :] - zz[:-1, :]) <= np.minimum(thr[1:, :], thr[:-1, :]))',
             '        rows = np.abs(zz[1:, :] - zz[:-1, :]) > np.minimum(thr[1:, :], thr[:-1, :])'),
    Mutation('perception_twin_sphere_not_area_uniform', 'sphere samples not area-uniform', 'dnnism_drake/vision/perception_math.py',
             '        nphi = _cells(2.0 * math.pi * r * s_max, h)',
             '        nphi = _cells(2.0 * math.pi * r, h)'),
    Mutation('perception_twin_pose_transposed', 'twin posed with R^T', 'dnnism_drake/vision/perception_math.py',
             '            np.matmul(self.points_local[sl], T[:3, :3].T, out=out[sl])',
             '            np.matmul(self.points_local[sl], T[:3, :3], out=out[sl])'),
    Mutation('perception_dbscan_off', 'DBSCAN skipped', 'dnnism_drake/vision/perception_math.py',
             '    if config.dbscan and P.shape[0]:',
             '    if False and P.shape[0]:'),
    Mutation('perception_previous_q', 'image paired with the previous q', 'dnnism_drake/vision/perception.py',
             '        if self._held:',
             '        if True:'),
    Mutation('perception_X_BC_port_ignored', 'calibrated camera pose ignored', 'dnnism_drake/vision/perception.py',
             '        X_BC = self._X_in.Eval(context).GetAsMatrix4() if self._X_in.HasValue(context) else None',
             '        X_BC = None'),
    # ---- Chapter 10, part 2: calibration maths
    # Ch. 10 part 2: the pipeline (scaled LT_z, the ray frame, voting/position, ICP target) and the CNNs
    Mutation("calib_lt_z_scaled_product", "z_j / h_j for z_j h_j in the scale law of LT_z", "dnnism_drake/vision/calibration_math.py",
             "        self._zh = self.depths * heights",
             "        self._zh = self.depths / heights"),
    Mutation("calib_lt_z_offset_not_rescaled", "offsets not rescaled by z_j / z", "dnnism_drake/vision/calibration_math.py",
             "        return np.zeros(2) if self._oz is None else np.mean(self._oz[sel], axis=0) / z",
             "        return np.zeros(2) if self._oz is None else np.mean(self.offsets[sel], axis=0)"),
    Mutation("true_intervals_end_inclusive", "interval end = its last true sample, not the first after it", "dnnism_drake/analysis/metrics.py",
             "    return [(float(t[i]), float(t[j]) if j < t.size else math.nan) for i, j in zip(starts, stops)]",
             "    return [(float(t[i]), float(t[j - 1]) if j < t.size else math.nan) for i, j in zip(starts, stops)]"),
    Mutation("calib_lt_z_depth_offset_sign", "the depth key subtracts the cell's offset", "dnnism_drake/vision/calibration_math.py",
             "        z = d + float(np.mean(self.depths[sel] - self.box_depths[sel, k]))",
             "        z = d - float(np.mean(self.depths[sel] - self.box_depths[sel, k]))"),
    Mutation("calib_box_depth_exclusive_box", "box depths without the last row and column (exclusive box)", "dnnism_drake/vision/calibration_math.py",
             "    z = z[max(b[1], 0):b[3] + 1, max(b[0], 0):b[2] + 1]",
             "    z = z[max(b[1], 0):b[3], max(b[0], 0):b[2]]"),
    Mutation("train_zoom_box_not_moved", "zoom/shift augmentation leaves the box in place", "dnnism_drake/vision/calibration_training.py",
             "            boxes[k] = nb",
             "            boxes[k] = boxes[k]"),
    Mutation("calib_ray_rotation_transposed", "R_c^v transposed (the ray frame turned the wrong way)", "dnnism_drake/vision/calibration_math.py",
             "    return np.eye(3) + s * K + (1.0 - float(d[2])) * (K @ K)",
             "    return (np.eye(3) + s * K + (1.0 - float(d[2])) * (K @ K)).T"),
    Mutation("calib_lookup_ray_not_inverted", "LT stores R_c^v R_b^c instead of (R_c^v)^T R_b^c", "dnnism_drake/vision/calibration_pipeline.py",
             "        R = np.stack([cm.ray_rotation(b, fx, fy, cx, cy).T @ Rn for b, Rn in zip(boxes, R)])",
             "        R = np.stack([cm.ray_rotation(b, fx, fy, cx, cy) @ Rn for b, Rn in zip(boxes, R)])"),
    Mutation("calib_query_ray_dropped", "the query forgets R_c^v", "dnnism_drake/vision/calibration_pipeline.py",
             "            R = cm.ray_rotation(box, *self.intrinsics) @ R",
             "            R = R"),
    Mutation("calib_position_first_frame_only", "p-hat of the first frame instead of the vote members' mean", "dnnism_drake/vision/calibration_pipeline.py",
             "        p = np.mean([ests[i].position for i in members], axis=0)",
             "        p = ests[found[0]].position"),
    Mutation("calib_scene_points_no_offset", "box sub-image back-projected without the principal-point shift", "dnnism_drake/vision/calibration_pipeline.py",
             "        P = camera_math.depth_to_points(sub, fx, fy, cx - u0, cy - v0)",
             "        P = camera_math.depth_to_points(sub, fx, fy, cx, cy)"),
    Mutation("calib_block_output_not_inverted", "X_BC output = T_b^c (not inverted)", "dnnism_drake/vision/calibration.py",
             "        return self._prior if r is None else rigid_transform(r.X_BC)",
             "        return self._prior if r is None else rigid_transform(r.T_bc)"),
    Mutation("nets_conv_transpose_no_flip", "transposed conv without the kernel flip", "dnnism_drake/vision/calibration_nets.py",
             "    w_eq = np.ascontiguousarray(w[:, :, ::-1, ::-1].transpose(1, 0, 2, 3))",
             "    w_eq = np.ascontiguousarray(w.transpose(1, 0, 2, 3))"),
    Mutation("nets_yolo_width_from_height", "box width scaled by the input height", "dnnism_drake/vision/calibration_nets.py",
             "    w = sg[:, 3] * input_width",
             "    w = sg[:, 3] * input_height"),
    Mutation("nets_detector_box_scale_u_from_w", "v scaled like u when mapping to the full image", "dnnism_drake/vision/calibration_nets.py",
             "        sx, sy = width / W, height / H",
             "        sx, sy = width / W, width / W"),
    Mutation("train_detector_no_box_loss", "YOLO loss without its box term", "dnnism_drake/vision/calibration_training.py",
             "    return (bce + lambda_box * box) / n",
             "    return (bce + 0.0 * box) / n"),
    Mutation("train_cda_autoencoder_not_denoiser", "CDA target = its input (not the robot-only image)", "dnnism_drake/vision/calibration_training.py",
             "                loss = torch.nn.functional.mse_loss(model(_nchw(torch, xb)), _nchw(torch, yb))",
             "                loss = torch.nn.functional.mse_loss(model(_nchw(torch, xb)), _nchw(torch, xb))"),
    Mutation("train_yolo_target_cell_y_by_width", "responsible cell row from the cell width", "dnnism_drake/vision/calibration_training.py",
             "    cx, cy = 0.5 * (x0 + x1) / (W / gw), 0.5 * (y0 + y1) / (H / gh)",
             "    cx, cy = 0.5 * (x0 + x1) / (W / gw), 0.5 * (y0 + y1) / (W / gw)"),
    Mutation("calib_backprojection_sign", "sign of the back-projection (10.5)", "dnnism_drake/vision/calibration_math.py",
             "    return np.array([(u - cx) * z / fx, (v - cy) * z / fy, z])",
             "    return np.array([(cx - u) * z / fx, (v - cy) * z / fy, z])"),
    Mutation("calib_backprojection_fx_fy_swapped", "f_x for f_y in (10.5)", "dnnism_drake/vision/calibration_math.py",
             "    return np.array([(u - cx) * z / fx, (v - cy) * z / fy, z])",
             "    return np.array([(u - cx) * z / fy, (v - cy) * z / fx, z])"),
    Mutation("calib_box_bottom_for_top", "v_min for v_max as the reference pixel (10.5)", "dnnism_drake/vision/calibration_math.py",
             "        return np.array([uc, b[3]])",
             "        return np.array([uc, b[1]])"),
    Mutation("calib_lt_offset_sign", "LT_z offset: reference - origin for origin - reference", "dnnism_drake/vision/calibration_math.py",
             "        return cls(B, P[:, 2], uv - ref, cells, box_depths)",
             "        return cls(B, P[:, 2], ref - uv, cells, box_depths)"),
    Mutation("calib_lt_z_argmax", "farthest box for the nearest in LT_z", "dnnism_drake/vision/calibration_math.py",
             "        idx = np.argsort(d, kind=\"stable\")[:k]",
             "        idx = np.argsort(-d, kind=\"stable\")[:k]"),
    Mutation("calib_latent_argmax", "argmax for argmin in (10.6)", "dnnism_drake/vision/calibration_math.py",
             "        return int(np.argmin(np.sum((self.latents - zz) ** 2, axis=1)))",
             "        return int(np.argmax(np.sum((self.latents - zz) ** 2, axis=1)))"),
    Mutation("calib_euler_order_reversed", "R_c R_b R_a for R_a R_b R_c in (10.7)", "dnnism_drake/vision/calibration_math.py",
             "    return (elementary_rotation(convention[0], a[0]) @ elementary_rotation(convention[1], a[1])\n            @ elementary_rotation(convention[2], a[2]))",
             "    return (elementary_rotation(convention[2], a[2]) @ elementary_rotation(convention[1], a[1])\n            @ elementary_rotation(convention[0], a[0]))"),
    Mutation("calib_rot_y_sign", "sign of sin in R_y", "dnnism_drake/vision/calibration_math.py",
             "        return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])",
             "        return np.array([[c, 0.0, -s], [0.0, 1.0, 0.0], [s, 0.0, c]])"),
    Mutation("calib_lt_sum_not_mean", "cell sum for the cell mean of z_j", "dnnism_drake/vision/calibration_math.py",
             "        return cls(sums / counts[:, None], A, convention)",
             "        return cls(sums, A, convention)"),
    Mutation("calib_vote_no_majority", "vote always averages all (no majority rule)", "dnnism_drake/vision/calibration_math.py",
             "    if best >= 2 and len(largest) == 1:",
             "    if best >= 99 and len(largest) == 1:"),
    Mutation("calib_vote_tie_ignored", "tie broken by the first cluster instead of averaging", "dnnism_drake/vision/calibration_math.py",
             "    if best >= 2 and len(largest) == 1:",
             "    if best >= 2:"),
    Mutation("calib_rotation_mean_no_det", "SVD projection without the det correction", "dnnism_drake/vision/calibration_math.py",
             "    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt)) or 1.0])",
             "    D = np.diag([1.0, 1.0, -1.0])"),
    Mutation("calib_pca_uncentred", "PCA without mean-centring", "dnnism_drake/vision/calibration_math.py",
             "        _, s, Vt = np.linalg.svd(X - self.mean, full_matrices=False)",
             "        _, s, Vt = np.linalg.svd(X, full_matrices=False)"),
    Mutation("calib_pca_last_components", "the last L right singular vectors", "dnnism_drake/vision/calibration_math.py",
             "        self.components = Vt[: self.latent_dim].copy()",
             "        self.components = Vt[-self.latent_dim:].copy()"),
    Mutation("calib_crop_no_square", "crop side from the width only", "dnnism_drake/vision/calibration_math.py",
             "    side = (1.0 + 2.0 * margin) * max(b[2] - b[0], b[3] - b[1])",
             "    side = (1.0 + 2.0 * margin) * (b[2] - b[0])"),
    Mutation("calib_icp_swapped_clouds", "source/target swapped in ICP (returns T_c^b)", "dnnism_drake/vision/calibration_math.py",
             "        r = reg.registration_icp(source, target, float(d), T, estimation, criteria)",
             "        r = reg.registration_icp(target, source, float(d), T, estimation, criteria)"),
    Mutation("calib_icp_no_chaining", "each ICP stage restarts from T_init", "dnnism_drake/vision/calibration_math.py",
             "        T = np.asarray(r.transformation).copy()\n        fitness",
             "        T_last = np.asarray(r.transformation).copy()\n        fitness"),
    Mutation("calib_pose_error_rotation_transposed", "tr(R_a R_b) for tr(R_a^T R_b)", "dnnism_drake/vision/calibration_math.py",
             "    c = 0.5 * (np.trace(Ra.T @ Rb) - 1.0)",
             "    c = 0.5 * (np.trace(Ra @ Rb) - 1.0)"),
    Mutation("calib_pose_error_cm_scale", "metres reported as cm", "dnnism_drake/vision/calibration_math.py",
             "    return PoseError(translation_cm=100.0 * float(np.linalg.norm(A[:3, 3] - B[:3, 3])),",
             "    return PoseError(translation_cm=float(np.linalg.norm(A[:3, 3] - B[:3, 3])),"),
    Mutation("calib_basin_or", "basin test with 'or' for 'and'", "dnnism_drake/vision/calibration_math.py",
             "    return bool(error.translation_cm <= max_translation_cm and error.rotation_deg <= max_rotation_deg)",
             "    return bool(error.translation_cm <= max_translation_cm or error.rotation_deg <= max_rotation_deg)"),
    # ---- Chapter 10, part 2: calibration data and detectors
    Mutation('calib_oracle_wrong_label', 'T0 box from the robot labels', 'dnnism_drake/vision/calibration_data.py',
             '        return np.isin(np.asarray(label), self.robot_labels)',
             '        return np.isin(np.asarray(label), self.robot_labels + 1)'),
    Mutation('calib_bbox_swapped_uv', 'box (u = column, v = row)', 'dnnism_drake/vision/calibration_data.py',
             '    return int(cols[0]), int(rows[0]), int(cols[-1]), int(rows[-1])',
             '    return int(rows[0]), int(cols[0]), int(rows[-1]), int(cols[-1])'),
    Mutation('calib_fg_sign', 'T1 foreground = nearer than the empty scene', 'dnnism_drake/vision/calibration_data.py',
             '            return valid & (bg - z > self.min_diff_m)',
             '            return valid & (z - bg > self.min_diff_m)'),
    Mutation('calib_blob_smallest', 'T1 largest blob', 'dnnism_drake/vision/calibration_data.py',
             '        k = 1 + int(np.argmax(areas))',
             '        k = 1 + int(np.argmin(areas))'),
    Mutation('calib_cc_wh_swapped', 'T1 box width from the blob height', 'dnnism_drake/vision/calibration_data.py',
             '        u1 = u0 + int(stats[k, cv2.CC_STAT_WIDTH]) - 1',
             '        u1 = u0 + int(stats[k, cv2.CC_STAT_HEIGHT]) - 1'),
    Mutation('calib_X_CB_not_inverted', 'T_b^c = X_CB (10.4)', 'dnnism_drake/vision/calibration_data.py',
             '                   X_WC=X_WC, X_BC=X_BC, X_CB=np.linalg.inv(X_BC), q=np.asarray(q, float).copy())',
             '                   X_WC=X_WC, X_BC=X_BC, X_CB=X_BC, q=np.asarray(q, float).copy())'),
    Mutation('calib_X_BC_ignores_base', 'X_BC without the base pose', 'dnnism_drake/vision/calibration_data.py',
             '        X_BC = np.linalg.solve(self.X_WB, X_WC)',
             '        X_BC = X_WC'),
    Mutation('calib_camera_pose_not_set', 'per-sample camera pose', 'dnnism_drake/vision/calibration_data.py',
             '        self.camera.sensor.SetX_PB(self._sensor_ctx, X)',
             '        self.camera.sensor.SetX_PB(self._sensor_ctx, self.camera.X_WC)'),
    Mutation('calib_composite_swapped', 'background behind the robot', 'dnnism_drake/vision/calibration_data.py',
             '    return np.where(m, np.asarray(rgb), np.asarray(background)).astype(np.uint8)',
             '    return np.where(m, np.asarray(background), np.asarray(rgb)).astype(np.uint8)'),
    Mutation('calib_rng_ignores_i', 'sample i seeded by (seed, i)', 'dnnism_drake/vision/calibration_data.py',
             '        rng = np.random.default_rng([config.seed, i])',
             '        rng = np.random.default_rng(config.seed)'),
    Mutation('calib_azimuth_swapped', 'camera azimuth from +x', 'dnnism_drake/vision/calibration_data.py',
             '        position = np.array([d * math.cos(az), d * math.sin(az), h])',
             '        position = np.array([d * math.sin(az), d * math.cos(az), h])'),
    Mutation('calib_relight_background', 'relighting only the robot', 'dnnism_drake/vision/calibration_data.py',
             '    out[m] *= gain * (1.0 + np.asarray(tint, dtype=np.float32))',
             '    out[~m] *= gain * (1.0 + np.asarray(tint, dtype=np.float32))'),
    Mutation('calib_focal_not_scaled', 'focal length scaled with the width', 'dnnism_drake/vision/calibration_data.py',
             '        f = self.focal_px_at_640 * self.width / 640.0',
             '        f = self.focal_px_at_640'),
]

DEFAULT_TESTS = ["tests/analysis/test_metrics.py", "tests/control", "tests/networks", "tests/observers", "tests/faults", "tests/rl",
                 "tests/loops/test_fault_diagnosis.py", "tests/hri/test_handover_math.py", "tests/hri/test_handover.py", "tests/hri/test_ergonomics.py", "tests/hri/test_script.py",
                 "tests/vision/test_perception_math.py", "tests/vision/test_perception.py",
                 "tests/vision/test_calibration_math.py", "tests/vision/test_calibration_data.py",
                 "tests/vision/test_calibration_pipeline.py", "tests/vision/test_calibration_nets.py",
                 "tests/loops/test_handover.py"]


def check_patterns(root: Path = ROOT) -> list[str]:
    """Problems with the table: each ``old`` must occur exactly once in its file."""
    problems = []
    for mu in MUTATIONS:
        text = (root / mu.path).read_text()
        count = text.count(mu.old)
        if count != 1:
            problems.append(f"{mu.name}: the pattern occurs {count} times in {mu.path} (expected exactly 1)")
    return problems


def _tree_files(root: Path) -> list[str]:
    out = subprocess.run(["git", "ls-files", "--cached", "--others", "--exclude-standard"], cwd=root,
                         check=True, capture_output=True, text=True).stdout
    return [p for p in out.splitlines() if p and (root / p).is_file()]


def run_one(mu: Mutation, tests: list[str], *, timeout: float, maxfail: int) -> tuple[str, list[str], float]:
    """Returns (status, failing test ids, seconds): status 'killed', 'SURVIVED' or 'error: ...'."""
    with tempfile.TemporaryDirectory(prefix=f"mut_{mu.name}_") as tmp:
        dst = Path(tmp)
        for rel in _tree_files(ROOT):
            target = dst / rel
            target.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(ROOT / rel, target)
        src = dst / mu.path
        text = src.read_text()
        if text.count(mu.old) != 1:
            return f"error: pattern found {text.count(mu.old)} times", [], 0.0
        src.write_text(text.replace(mu.old, mu.new))
        env = dict(os.environ, PYTHONPATH=str(dst), MPLBACKEND="Agg")
        probe = subprocess.run([sys.executable, "-c", "import dnnism_drake; print(dnnism_drake.__file__)"],
                               cwd=dst, env=env, capture_output=True, text=True)
        if not probe.stdout.strip().startswith(str(dst)):
            return f"error: the copy is not imported ({probe.stdout.strip() or probe.stderr.strip()})", [], 0.0
        t0 = time.perf_counter()
        try:
            res = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-rf",
                                  f"--maxfail={maxfail}", *tests], cwd=dst, env=env, capture_output=True, text=True,
                                 timeout=timeout)
        except subprocess.TimeoutExpired:
            return "error: timeout", [], time.perf_counter() - t0
        dt = time.perf_counter() - t0
        failed = re.findall(r"^(?:FAILED|ERROR) (\S+)", res.stdout, flags=re.M)
        if res.returncode == 0:
            return "SURVIVED", [], dt
        if not failed:
            tail = res.stdout.strip().splitlines()[-1:] or res.stderr.strip().splitlines()[-1:]
            return f"error: pytest exit {res.returncode} ({tail[0] if tail else ''})", [], dt
        return "killed", failed, dt


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", nargs="*", help="mutation names (default: all)")
    ap.add_argument("--tests", nargs="*", default=DEFAULT_TESTS, help="pytest paths (default tests)")
    ap.add_argument("--maxfail", type=int, default=3, help="stop each run after this many failures")
    ap.add_argument("--timeout", type=float, default=1800.0, help="seconds per mutation")
    ap.add_argument("--list", action="store_true", help="list the mutations and exit")
    args = ap.parse_args(argv)
    problems = check_patterns()
    if problems:
        print("\n".join(problems), file=sys.stderr)
        return 2
    chosen = [mu for mu in MUTATIONS if not args.only or mu.name in args.only]
    if args.list:
        for mu in chosen:
            print(f"{mu.name:32s} {mu.path:45s} {mu.law}")
        return 0
    print("| mutation | law | result | tests that fail (first {}) | s |".format(args.maxfail))
    print("|---|---|---|---|---|")
    survived = 0
    for mu in chosen:
        status, failed, dt = run_one(mu, args.tests, timeout=args.timeout, maxfail=args.maxfail)
        survived += status != "killed"
        short = ", ".join(f.split("/")[-1] for f in failed) or "-"
        print(f"| {mu.name} | {mu.law} | {status} | {short} | {dt:.0f} |", flush=True)
    return 1 if survived else 0


if __name__ == "__main__":
    sys.exit(main())
